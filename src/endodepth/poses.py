"""The one pose-table format: ``cam_from_world`` poses as Parquet rows (docs/data-formats.md).

A pose table has one row per camera: its index columns (``frame`` for the synthetic truth,
``frame_pos, frame`` for the sparse data), then :data:`POSE_COLUMNS`, the unit quaternion
``qw, qx, qy, qz`` (w >= 0, as COLMAP) and the translation ``tx, ty, tz`` of the 4x4
``cam_from_world`` (world-to-camera) pose, ``p_cam = R p_world + t``.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from endodepth.geometry import make_pose, matrix_from_quaternion, quaternion_from_matrix

__all__ = ["POSE_COLUMNS", "read_pose_table", "write_pose_table"]

POSE_COLUMNS = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"]


def write_pose_table(
    path: str | os.PathLike, index: dict[str, np.ndarray], cam_from_world: np.ndarray
) -> None:
    """Write ``cam_from_world: (N, 4, 4)`` with the int64 ``index`` columns ``{name: (N,)}``
    first, in their order."""
    poses = [
        np.concatenate([quaternion_from_matrix(pose[:3, :3]), pose[:3, 3]])
        for pose in cam_from_world
    ]
    table = pd.DataFrame(np.asarray(poses).reshape(-1, 7), columns=POSE_COLUMNS)
    for position, (name, values) in enumerate(index.items()):
        table.insert(position, name, np.asarray(values, dtype=np.int64))
    table.to_parquet(path, index=False)


def read_pose_table(path: str | os.PathLike, index: list[str]) -> tuple[pd.DataFrame, np.ndarray]:
    """The ``index`` columns (sorted by the first) and ``cam_from_world: (N, 4, 4)`` float64 of a
    table written by :func:`write_pose_table`; ``ValueError`` naming the file and the missing
    columns."""
    table = pd.read_parquet(path)
    expected = index + POSE_COLUMNS
    missing = [column for column in expected if column not in table.columns]
    if missing:
        raise ValueError(f"pose table {path} lacks columns {missing}; expected {expected}")
    table = table.sort_values(index[0])
    values = table[POSE_COLUMNS].to_numpy(np.float64)
    poses = [make_pose(matrix_from_quaternion(row[:4]), row[4:]) for row in values]
    return table[index].reset_index(drop=True), np.asarray(poses).reshape(-1, 4, 4)
