"""Ground truth of a synthetic subject (``truth/``), kept apart from what the pipeline reads.

- ``camera.json``: the endoscope (:func:`endodepth.camera.write_camera`).
- ``poses.parquet``: one row per video frame, ``frame, qw, qx, qy, qz, tx, ty, tz`` (the pose
  table of :mod:`endodepth.poses`): ``cam_from_world`` (world-to-camera, world = CT frame, mm).
- ``depth.npz``: ``depth`` float32 ``(N, H, W)`` z-depth in mm on the raw distorted pixel grid,
  0 outside the field of view or where no surface is hit; ``frame`` int64 ``(N,)``.
- ``calibration_poses.parquet``: the same columns for ``cam_from_board`` of each calibration
  video frame.

Every writer is byte-deterministic (fixed zip timestamps).
"""

from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from endodepth.camera import Camera, read_camera
from endodepth.poses import read_pose_table, write_pose_table

__all__ = [
    "Truth",
    "read_depth",
    "read_poses",
    "read_truth",
    "write_depth",
    "write_poses",
]

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class Truth:
    """``camera``, ``frames: (N,)``, ``cam_from_world: (N, 4, 4)``, ``depth: (N, H, W)`` mm."""

    camera: Camera
    frames: np.ndarray
    cam_from_world: np.ndarray
    depth: np.ndarray


def write_poses(path: str | os.PathLike, cam_from_world: np.ndarray) -> None:
    """Pose table ``frame, qw, ..., tz`` of ``cam_from_world: (N, 4, 4)``, frames 0..N-1."""
    write_pose_table(path, {"frame": np.arange(len(cam_from_world))}, cam_from_world)


def read_poses(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(frames: (N,), cam_from_world: (N, 4, 4))`` from a table written by :func:`write_poses`."""
    frames, cam_from_world = read_pose_table(path, ["frame"])
    return frames["frame"].to_numpy(np.int64), cam_from_world


def write_depth(path: str | os.PathLike, depth: np.ndarray, level: int = 1) -> None:
    """``depth.npz`` holding ``depth`` float32 ``(N, H, W)`` and ``frame`` ``(N,)``, deflated
    with fixed zip timestamps (``np.savez_compressed`` is not byte-deterministic)."""
    arrays = {"depth": depth.astype(np.float32), "frame": np.arange(len(depth), dtype=np.int64)}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue(), compresslevel=level)


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Depth ``(N, H, W)`` float32 mm from ``depth.npz``."""
    with np.load(path) as archive:
        if "depth" not in archive:
            raise ValueError(f"{path} holds no 'depth' array; is it a truth/depth.npz?")
        return archive["depth"]


def read_truth(folder: str | os.PathLike) -> Truth:
    """Everything in a ``truth/`` folder (camera, video poses, depth)."""
    folder = Path(folder)
    camera = read_camera(folder / "camera.json")
    frames, cam_from_world = read_poses(folder / "poses.parquet")
    return Truth(camera, frames, cam_from_world, read_depth(folder / "depth.npz"))
