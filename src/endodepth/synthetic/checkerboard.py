"""The calibration video: a planar checkerboard filmed by the endoscope from varied poses.

The board is rendered exactly through the distorted camera (ray-plane intersection of 2 x 2
sub-pixel rays per pixel, i.e. box-filtered edges), lit by the same point light at the camera and
captured by the same sensor (vignetting, noise, border). Board frame: the first inner corner at
the origin, x along the ``columns`` inner corners, y along the rows, z = 0 on the board (OpenCV's
object-point order, row-major with x fastest); squares are ``square_mm`` wide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from endodepth.camera import Camera, fov_mask, pixel_rays, project_points
from endodepth.geometry import make_pose, transform
from endodepth.options import StageOptions
from endodepth.synthetic.sensor import Sensor

__all__ = ["Board", "BoardRenderer", "board_poses", "calibration_video"]

WHITE, BLACK = 0.85, 0.04


@dataclass(frozen=True)
class Board(StageOptions):
    """Checkerboard with ``inner_corners = (columns, rows)`` and square side ``square_mm``
    (config section ``synthetic.board``)."""

    section: ClassVar[str] = "synthetic.board"

    inner_corners: tuple[int, int] = (9, 6)
    square_mm: float = 2.0

    def corners(self) -> np.ndarray:
        """Inner corners ``(columns * rows, 3)`` in the board frame (mm), OpenCV order."""
        columns, rows = self.inner_corners
        j, i = np.mgrid[0:rows, 0:columns]
        grid = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=-1)
        return grid * self.square_mm

    def outline(self, samples: int = 12) -> np.ndarray:
        """Points ``(4 * samples, 3)`` on the border of the board plus half a square of white paper
        around it (mm): all of it must be seen for OpenCV to find the board."""
        columns, rows = self.inner_corners
        low, high = -1.5 * self.square_mm, np.array([columns + 0.5, rows + 0.5]) * self.square_mm
        t = np.linspace(0.0, 1.0, samples, endpoint=False)
        x = low + t * (high[0] - low)
        y = low + t * (high[1] - low)
        edges = [
            np.stack([x, np.full_like(x, low)], -1),
            np.stack([np.full_like(y, high[0]), y], -1),
            np.stack([x[::-1] + (high[0] - low) / samples, np.full_like(x, high[1])], -1),
            np.stack([np.full_like(y, low), y[::-1] + (high[1] - low) / samples], -1),
        ]
        return np.concatenate([np.concatenate(edges), np.zeros((4 * samples, 1))], axis=1)

    def centre(self) -> np.ndarray:
        """Centre of the inner-corner grid ``(3,)`` in the board frame (mm)."""
        columns, rows = self.inner_corners
        return np.array([(columns - 1) / 2.0, (rows - 1) / 2.0, 0.0]) * self.square_mm

    def albedo(self, xy: np.ndarray) -> np.ndarray:
        """Printed reflectance at board coordinates ``xy: (..., 2)`` mm: squares inside the
        ``(columns + 1) x (rows + 1)`` board, white paper around it."""
        columns, rows = self.inner_corners
        cell = np.floor(xy / self.square_mm).astype(np.int64) + 1
        on_board = (cell[..., 0] >= 0) & (cell[..., 0] <= columns)
        on_board &= (cell[..., 1] >= 0) & (cell[..., 1] <= rows)
        black = on_board & ((cell[..., 0] + cell[..., 1]) % 2 == 0)
        return np.where(black, BLACK, WHITE)


def board_poses(
    rng: np.random.Generator,
    camera: Camera,
    board: Board,
    count: int,
    distance_mm: tuple[float, float] = (8.0, 18.0),
    max_tilt_deg: float = 40.0,
    margin_px: float = 8.0,
    min_square_px: float = 9.0,
) -> np.ndarray:
    """``cam_from_board: (count, 4, 4)`` poses with every inner corner inside the field of view
    (``margin_px`` from its edge), tilted by up to ``max_tilt_deg``, spread over the image, with
    every square at least ``min_square_px`` wide in a 320-pixel-wide image, proportionally in
    others (so that OpenCV finds it)."""
    columns, rows = board.inner_corners
    min_square = min_square_px * camera.width / 320.0
    poses = []
    while len(poses) < count:
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        off_axis = np.radians(55.0) * np.sqrt(rng.uniform())
        direction = np.array(
            [
                np.sin(off_axis) * np.cos(azimuth),
                np.sin(off_axis) * np.sin(azimuth),
                np.cos(off_axis),
            ]
        )
        tilt_axis = np.array([np.cos(azimuth + np.pi / 2.0), np.sin(azimuth + np.pi / 2.0), 0.0])
        tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg))
        spin = Rotation.from_rotvec([0.0, 0.0, rng.uniform(-np.pi / 6.0, np.pi / 6.0)])
        rotation = (Rotation.from_rotvec(tilt * tilt_axis) * spin).as_matrix()
        centre = rng.uniform(*distance_mm) * direction
        cam_from_board = make_pose(rotation, centre - rotation @ board.centre())
        seen = transform(cam_from_board, np.concatenate([board.corners(), board.outline()]))
        uv, z = project_points(seen, camera)
        radius = np.linalg.norm(uv - np.asarray(camera.fov_centre), axis=1)
        grid = uv[: columns * rows].reshape(rows, columns, 2)
        square = min(
            np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
            np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
        )
        facing = rotation[:, 2] @ direction
        visible = (z > 1.0).all() and (radius < camera.fov_radius - margin_px).all()
        if visible and facing > 0.6 and square >= min_square:
            poses.append(cam_from_board)
    return np.stack(poses)


class BoardRenderer:
    """Renders the checkerboard through one camera (radiance, linear)."""

    def __init__(self, camera: Camera, board: Board, supersampling: int = 2) -> None:
        self.camera, self.board, self.supersampling = camera, board, supersampling
        s = supersampling
        rays = pixel_rays(camera, s).reshape(camera.height, s, camera.width, s, 3)
        self.inside = fov_mask(camera)
        self.rays = rays.transpose(0, 2, 1, 3, 4)[self.inside].reshape(-1, 3).astype(np.float32)
        self.length = np.linalg.norm(self.rays, axis=1)

    def render(self, cam_from_board: np.ndarray) -> np.ndarray:
        """Radiance ``(H, W, 3)`` float32 of the board seen from ``cam_from_board: (4, 4)``."""
        rotation = cam_from_board[:3, :3].astype(np.float32)
        translation = cam_from_board[:3, 3].astype(np.float32)
        facing = self.rays @ rotation[:, 2]
        hit = facing > 1e-6
        depth = np.divide(
            rotation[:, 2] @ translation, facing, out=np.zeros_like(facing), where=hit
        )
        xy = (self.rays @ rotation[:, :2]) * depth[:, None] - translation @ rotation[:, :2]
        albedo = np.where(hit, self.board.albedo(xy), 0.0)
        distance_sq = np.maximum(depth * self.length, 1e-3) ** 2
        radiance = albedo * facing / (self.length * distance_sq)
        image = np.zeros((self.camera.height, self.camera.width), dtype=np.float32)
        image[self.inside] = radiance.reshape(-1, self.supersampling**2).mean(axis=1)
        return np.repeat(image[..., None], 3, axis=-1)


def calibration_video(
    camera: Camera,
    board: Board,
    count: int,
    pose_rng: np.random.Generator,
    noise_rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` frames of the board: ``(cam_from_board: (count, 4, 4), frames: (count, H, W, 3)``
    uint8 RGB), captured with the endoscope's sensor (exposure set anew for every pose)."""
    cam_from_board = board_poses(pose_rng, camera, board, count)
    renderer = BoardRenderer(camera, board)
    sensor = Sensor(camera, adaptation=1.0)
    frames = np.stack([sensor.capture(renderer.render(p), noise_rng) for p in cam_from_board])
    return cam_from_board, frames
