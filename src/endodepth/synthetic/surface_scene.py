"""Check scene with analytic ground truth for the training tests and bench/training_step.py.

A smooth height-field surface ``z = f(x, y)`` in millimetres, seen by a pinhole camera that
moves over it looking along +z. Depth maps are rendered with Open3D ray casting
(:func:`endodepth.synthetic.render.pinhole_depth`); sparse points are sampled on the surface
and projected with :mod:`endodepth.geometry`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import open3d as o3d
import pandas as pd

from endodepth.geometry import backproject, invert, make_pose, project, transform
from endodepth.synthetic.render import make_scene, pinhole_depth
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "circular_mask",
    "height_field_mesh",
    "intrinsics",
    "look_down",
    "make_video",
    "shade",
    "surface_height",
    "surface_mesh",
    "trajectory",
]


def surface_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The surface, 40 mm in front of the trajectory, with a few mm of relief."""
    return 40.0 + 4.0 * np.sin(x / 9.0) * np.cos(y / 11.0) + 2.0 * np.sin((x + y) / 5.0)


def height_field_mesh(
    xs: np.ndarray, ys: np.ndarray, height: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the height field ``z = height(x, y)`` over the grid ``xs: (X,)`` by
    ``ys: (Y,)``: ``vertices: (Y * X, 3)`` row by row, ``triangles: (2 (Y - 1) (X - 1), 3)``,
    two per grid cell."""
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.stack([gx, gy, height(gx, gy)], axis=-1).reshape(-1, 3)
    index = np.arange(gx.size).reshape(gx.shape)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    triangles = np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])
    return vertices, triangles


def surface_mesh(extent: float = 120.0, cells: int = 240) -> o3d.t.geometry.RaycastingScene:
    """Raycasting scene of the surface over ``[-extent, extent]^2``."""
    grid = np.linspace(-extent, extent, cells + 1)
    return make_scene(*height_field_mesh(grid, grid, surface_height))


def look_down(position: np.ndarray, yaw: float, tilt: tuple[float, float]) -> np.ndarray:
    """``cam_from_world`` of a camera at ``position`` looking roughly along +z."""
    cz, sz = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ax, ay = tilt
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(ax), -np.sin(ax)], [0.0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0.0, np.sin(ay)], [0.0, 1.0, 0.0], [-np.sin(ay), 0.0, np.cos(ay)]])
    world_from_cam_rotation = rz @ ry @ rx
    return invert(make_pose(world_from_cam_rotation, position))


def intrinsics(height: int, width: int) -> np.ndarray:
    focal = 0.8 * width
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0, 0, 1.0]])


def trajectory(n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """``(N, 4, 4)`` cam_from_world along a smooth random path, ~0.4 mm per frame."""
    t = np.arange(n_frames)
    phase = rng.uniform(0, 2 * np.pi, 4)
    x = 0.4 * t + 3.0 * np.sin(t / 15.0 + phase[0])
    y = 5.0 * np.sin(t / 20.0 + phase[1])
    z = 4.0 * np.sin(t / 25.0 + phase[2])
    poses = [
        look_down(
            np.array([x[i], y[i], z[i]]),
            0.2 * np.sin(t[i] / 30.0 + phase[3]),
            (0.1 * np.sin(t[i] / 17.0), 0.1 * np.cos(t[i] / 23.0)),
        )
        for i in range(n_frames)
    ]
    return np.stack(poses)


def circular_mask(height: int, width: int) -> np.ndarray:
    v, u = np.mgrid[0:height, 0:width]
    radius = 0.55 * np.hypot(height, width) / 2 * 1.1
    return (u - (width - 1) / 2) ** 2 + (v - (height - 1) / 2) ** 2 <= radius**2


def shade(depth: np.ndarray, points_world: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """RGB uint8: vessel-like texture on the surface, lit by a light at the camera (1/z^2)."""
    x, y = points_world[..., 0], points_world[..., 1]
    texture = 0.6 + 0.25 * np.sin(x * 1.3) * np.sin(y * 1.1) + 0.15 * np.sin((x - 2 * y) * 0.7)
    light = np.clip((30.0 / depth) ** 2, 0, 1.5)
    value = np.clip(texture * light, 0, 1)
    rgb = np.stack([value, 0.55 * value, 0.45 * value], axis=-1)
    return (np.where(mask[..., None], rgb, 0) * 255).astype(np.uint8)


def make_video(
    n_frames: int = 40,
    height: int = 64,
    width: int = 80,
    n_points: int = 3000,
    seed: int = 0,
    scene: o3d.t.geometry.RaycastingScene | None = None,
) -> tuple[SparseVideo, np.ndarray]:
    """A SparseVideo of the surface and its true dense depth ``(N, H, W)``."""
    rng = np.random.default_rng(seed)
    scene = scene or surface_mesh()
    K = intrinsics(height, width)
    cam_from_world = trajectory(n_frames, rng)
    mask = circular_mask(height, width)
    depths, images = [], []
    for pose in cam_from_world:
        depth = pinhole_depth(scene, K, pose, height, width)
        points_world = transform(invert(pose), backproject(depth, K))
        depths.append(depth)
        images.append(shade(depth, points_world, mask))
    xy = rng.uniform(-20, 45, size=(n_points, 2))
    xyz = np.column_stack([xy, surface_height(xy[:, 0], xy[:, 1])])
    rows = []
    for j, pose in enumerate(cam_from_world):
        uv, z = project(transform(pose, xyz), K)
        pixel = np.rint(uv).astype(int)
        inside = (z > 0) & (pixel[:, 0] >= 0) & (pixel[:, 0] < width)
        inside &= (pixel[:, 1] >= 0) & (pixel[:, 1] < height)
        inside[inside] = mask[pixel[inside, 1], pixel[inside, 0]]
        for n in np.flatnonzero(inside):
            rows.append((j, n, uv[n, 0], uv[n, 1], z[n]))
    observations = pd.DataFrame(rows, columns=["frame_pos", "point", "u", "v", "depth"])
    track = np.bincount(observations["point"], minlength=n_points)
    sigma = track[track > 0].mean()
    points = pd.DataFrame(
        {
            "point": np.arange(n_points),
            "x": xyz[:, 0],
            "y": xyz[:, 1],
            "z": xyz[:, 2],
            "track_length": track,
            "weight": 1.0 - np.exp(-track / sigma),
        }
    )
    video = SparseVideo(
        images=np.stack(images),
        mask=mask,
        K=K,
        frame_index=np.arange(n_frames),
        cam_from_world=cam_from_world,
        points=points[points["track_length"] > 0].reset_index(drop=True),
        observations=observations,
    )
    return video, np.stack(depths)
