"""Ground truth of a synthetic subject (``truth/``), kept apart from what the pipeline reads.

- ``camera.json``: the endoscope (:meth:`endodepth.camera.Camera.to_dict`).
- ``poses.parquet``: one row per video frame, ``frame, qw, qx, qy, qz, tx, ty, tz``:
  ``cam_from_world`` (world-to-camera, world = CT frame, mm), quaternion (w, x, y, z).
- ``depth.npz``: ``depth`` float32 ``(N, H, W)`` z-depth in mm on the raw distorted pixel grid,
  0 outside the field of view or where no surface is hit; ``frame`` int64 ``(N,)``.
- ``calibration_poses.parquet``: the same columns for ``cam_from_board`` of each calibration
  video frame.

Every writer is byte-deterministic (fixed zip timestamps).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from endodepth.camera import Camera
from endodepth.geometry import make_pose, matrix_from_quaternion, quaternion_from_matrix

__all__ = [
    "POSE_COLUMNS",
    "Truth",
    "read_depth",
    "read_poses",
    "read_truth",
    "write_camera",
    "write_depth",
    "write_poses",
]

POSE_COLUMNS = ["frame", "qw", "qx", "qy", "qz", "tx", "ty", "tz"]
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class Truth:
    """``camera``, ``frames: (N,)``, ``cam_from_world: (N, 4, 4)``, ``depth: (N, H, W)`` mm."""

    camera: Camera
    frames: np.ndarray
    cam_from_world: np.ndarray
    depth: np.ndarray


def write_camera(path: str | os.PathLike, camera: Camera) -> None:
    """``camera.json`` (indented, sorted keys)."""
    Path(path).write_text(json.dumps(camera.to_dict(), indent=2, sort_keys=True) + "\n")


def write_poses(path: str | os.PathLike, cam_from_world: np.ndarray) -> None:
    """Parquet table :data:`POSE_COLUMNS` of ``cam_from_world: (N, 4, 4)``, frames 0..N-1."""
    quaternions = np.stack([quaternion_from_matrix(pose[:3, :3]) for pose in cam_from_world])
    table = pd.DataFrame(
        np.concatenate([quaternions, cam_from_world[:, :3, 3]], axis=1), columns=POSE_COLUMNS[1:]
    )
    table.insert(0, "frame", np.arange(len(cam_from_world), dtype=np.int64))
    table.to_parquet(path, index=False)


def read_poses(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(frames: (N,), cam_from_world: (N, 4, 4))`` from a table written by :func:`write_poses`."""
    table = pd.read_parquet(path)
    missing = set(POSE_COLUMNS) - set(table.columns)
    if missing:
        raise ValueError(
            f"pose table {path} lacks columns {sorted(missing)}; expected {POSE_COLUMNS}"
        )
    poses = [
        make_pose(
            matrix_from_quaternion(row[["qw", "qx", "qy", "qz"]].to_numpy(float)),
            row[["tx", "ty", "tz"]].to_numpy(float),
        )
        for _, row in table.iterrows()
    ]
    return table["frame"].to_numpy(np.int64), np.stack(poses)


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
    camera = Camera.from_dict(json.loads((folder / "camera.json").read_text()))
    frames, cam_from_world = read_poses(folder / "poses.parquet")
    return Truth(camera, frames, cam_from_world, read_depth(folder / "depth.npz"))
