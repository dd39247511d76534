"""Small rendered scenes for the training-data tests, with their exact ground truth.

- :func:`render_terrain`: a textured height field (mm) seen from above by a moving, distorted
  endoscope camera with a circular black border and a co-located light (inverse-square falloff).
- :func:`render_checkerboard`: a planar checkerboard seen from varied viewpoints by that camera.

Rays come from :func:`endodepth.camera.pixel_rays` (the project's lens model) and are cast with
Open3D (:func:`endodepth.synthetic.render.cast`), so the truth is independent of OpenCV's
calibration and undistortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from endodepth.camera import Camera, fov_mask, pixel_rays
from endodepth.geometry import make_pose
from endodepth.synthetic.render import cast, make_scene
from endodepth.synthetic.surface_scene import height_field_mesh

CAMERA = Camera(
    width=240,
    height=200,
    fx=150.0,
    fy=151.0,
    cx=121.3,
    cy=98.6,
    distortion=(-0.22, 0.05, 0.001, -0.0005, 0.0),
    fov_centre=(120.0, 100.0),
    fov_radius=118.0,
)
TEXTURE_PX_PER_MM = 12.0
TERRAIN_BOUNDS = (-40.0, 120.0, -40.0, 40.0)  # x_min, x_max, y_min, y_max in mm


@dataclass(frozen=True)
class RenderedVideo:
    """Frames ``(N, H, W, 3)`` uint8 RGB, z-depth ``(N, H, W)`` (0 outside), poses ``(N, 4, 4)``."""

    frames: np.ndarray
    depth: np.ndarray
    cam_from_world: np.ndarray


def terrain_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Surface height ``z`` (mm) of the terrain at world ``(x, y)`` (mm)."""
    return 3.0 * np.sin(x / 7.0) * np.cos(y / 9.0) + 2.0 * np.sin((x + y) / 5.0)


def _terrain_mesh(spacing: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the terrain over :data:`TERRAIN_BOUNDS`."""
    x_min, x_max, y_min, y_max = TERRAIN_BOUNDS
    xs, ys = np.arange(x_min, x_max, spacing), np.arange(y_min, y_max, spacing)
    return height_field_mesh(xs, ys, terrain_height)


def _texture(seed: int) -> np.ndarray:
    """Multi-scale blob texture ``(h, w)`` float32 in [0, 1] covering the terrain bounds."""
    rng = np.random.default_rng(seed)
    x_min, x_max, y_min, y_max = TERRAIN_BOUNDS
    width = int((x_max - x_min) * TEXTURE_PX_PER_MM)
    height = int((y_max - y_min) * TEXTURE_PX_PER_MM)
    texture = np.zeros((height, width), np.float32)
    for cell, weight in [(64, 1.0), (24, 0.8), (10, 0.6), (5, 0.3)]:
        coarse = rng.random((height // cell + 2, width // cell + 2)).astype(np.float32)
        texture += weight * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    return np.clip((texture - 0.5) * 2.2 + 0.5, 0.0, 1.0)


def terrain_trajectory(count: int) -> np.ndarray:
    """``cam_from_world (count, 4, 4)``: looking down, moving along +x with a sideways sway."""
    poses = []
    for i in range(count):
        s = i / max(count - 1, 1)
        centre = np.array([80.0 * s, 6.0 * np.sin(2 * np.pi * s), 32.0 + 4.0 * np.cos(np.pi * s)])
        yaw, tilt = 0.25 * np.sin(np.pi * s), 0.12 * np.cos(2 * np.pi * s)
        down = np.diag([1.0, -1.0, -1.0])
        rz = cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0]
        rx = cv2.Rodrigues(np.array([tilt, 0.0, 0.0]))[0]
        world_from_cam_rotation = rz @ down @ rx
        rotation = world_from_cam_rotation.T
        poses.append(make_pose(rotation, -rotation @ centre))
    return np.stack(poses)


def render_terrain(count: int = 40, seed: int = 0, camera: Camera = CAMERA) -> RenderedVideo:
    """Render ``count`` frames of the terrain along :func:`terrain_trajectory`."""
    scene = make_scene(*_terrain_mesh())
    texture = _texture(seed)
    rays_cam = pixel_rays(camera).reshape(-1, 3)
    inside = fov_mask(camera)
    rng = np.random.default_rng(seed + 1)
    frames, depths, poses = [], [], terrain_trajectory(count)
    x_min, _, y_min, _ = TERRAIN_BOUNDS
    for cam_from_world in poses:
        rotation = cam_from_world[:3, :3]
        centre = -rotation.T @ cam_from_world[:3, 3]
        directions = rays_cam @ rotation
        hit = cast(scene, np.broadcast_to(centre, directions.shape), directions)
        depth = hit["t_hit"].astype(np.float64)  # rays have z = 1: t is z-depth
        depth[~np.isfinite(depth)] = 0.0
        points = centre + directions * depth[:, None]
        shape = (camera.height, camera.width)
        map_x = ((points[:, 0] - x_min) * TEXTURE_PX_PER_MM).astype(np.float32).reshape(shape)
        map_y = ((points[:, 1] - y_min) * TEXTURE_PX_PER_MM).astype(np.float32).reshape(shape)
        albedo = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR).ravel()
        distance = depth * np.linalg.norm(rays_cam, axis=1)
        light = np.clip((28.0 / np.maximum(distance, 1e-6)) ** 2, 0.0, 1.6)
        value = (0.15 + 0.85 * albedo) * light * 260.0
        value = value.reshape(camera.height, camera.width) * inside
        value += rng.normal(0.0, 1.5, value.shape) * inside
        gray = np.clip(value, 0, 255)
        rgb = np.stack([gray, gray * 0.55, gray * 0.45], axis=-1).astype(np.uint8)
        frames.append(rgb)
        depths.append(depth.reshape(camera.height, camera.width) * inside)
    return RenderedVideo(np.stack(frames), np.stack(depths), poses)


def board_poses(count: int, seed: int, inner_corners: tuple[int, int], square_mm: float):
    """``cam_from_world (count, 4, 4)`` viewing the board (world z = 0 plane) from varied angles."""
    rng = np.random.default_rng(seed)
    centre = np.array([(inner_corners[0] - 1) / 2, (inner_corners[1] - 1) / 2, 0.0]) * square_mm
    poses = []
    for _ in range(count):
        angles = rng.uniform(-0.45, 0.45, 3) * np.array([1.0, 1.0, 0.6])
        rotation = cv2.Rodrigues(angles)[0]
        distance = rng.uniform(0.65, 0.95) * square_mm * (inner_corners[0] + 1)
        offset = rng.uniform(-0.3, 0.3, 2) * distance
        translation = np.array([offset[0], offset[1], distance]) - rotation @ centre
        poses.append(make_pose(rotation, translation))
    return np.stack(poses)


def render_checkerboard(
    count: int = 20,
    seed: int = 0,
    inner_corners: tuple[int, int] = (9, 6),
    square_mm: float = 2.0,
    camera: Camera = CAMERA,
) -> np.ndarray:
    """Frames ``(count, H, W, 3)`` uint8 of a checkerboard (2x2 supersampled, FoV border)."""
    s = 2
    rays_cam = pixel_rays(camera, supersampling=s).reshape(-1, 3)
    inside = fov_mask(camera)
    frames = []
    for cam_from_world in board_poses(count, seed, inner_corners, square_mm):
        rotation, translation = cam_from_world[:3, :3], cam_from_world[:3, 3]
        centre = -rotation.T @ translation
        directions = rays_cam @ rotation
        t = -centre[2] / directions[:, 2]
        xy = centre[:2] + directions[:, :2] * t[:, None]
        cells = np.floor(xy / square_mm).astype(int) + 1
        on_board = (
            (cells[:, 0] >= 0)
            & (cells[:, 0] <= inner_corners[0])
            & (cells[:, 1] >= 0)
            & (cells[:, 1] <= inner_corners[1])
        )
        white = ((cells[:, 0] + cells[:, 1]) % 2 == 0) | ~on_board
        value = np.where(white, 210.0, 35.0) * (t > 0)
        value = value.reshape(camera.height, s, camera.width, s).mean(axis=(1, 3)) * inside
        frames.append(np.repeat(value[..., None], 3, axis=-1).astype(np.uint8))
    return np.stack(frames)
