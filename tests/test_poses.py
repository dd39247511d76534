"""The pose table (endodepth.poses): round trip of cam_from_world and its index columns."""

import numpy as np
import pandas as pd
import pytest

from endodepth.geometry import make_pose, matrix_from_quaternion
from endodepth.poses import POSE_COLUMNS, read_pose_table, write_pose_table


def random_poses(n: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    quaternions = rng.normal(size=(n, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    return np.stack([make_pose(matrix_from_quaternion(q), rng.normal(size=3)) for q in quaternions])


def test_pose_table_round_trip(tmp_path):
    cam_from_world = random_poses(5)
    index = {"frame_pos": np.arange(5), "frame": np.array([0, 3, 6, 9, 12])}
    write_pose_table(tmp_path / "frames.parquet", index, cam_from_world)
    table = pd.read_parquet(tmp_path / "frames.parquet")
    assert list(table.columns) == ["frame_pos", "frame", *POSE_COLUMNS]
    assert (table["qw"] >= 0).all()
    frames, loaded = read_pose_table(tmp_path / "frames.parquet", ["frame_pos", "frame"])
    np.testing.assert_allclose(loaded, cam_from_world, atol=1e-12)
    np.testing.assert_array_equal(frames["frame"], index["frame"])


def test_pose_table_is_read_in_index_order_and_checked(tmp_path):
    cam_from_world = random_poses(3)
    write_pose_table(tmp_path / "poses.parquet", {"frame": [2, 0, 1]}, cam_from_world)
    frames, loaded = read_pose_table(tmp_path / "poses.parquet", ["frame"])
    assert frames["frame"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(loaded, cam_from_world[[1, 2, 0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"poses.parquet lacks columns \['frame_pos'\]"):
        read_pose_table(tmp_path / "poses.parquet", ["frame_pos", "frame"])
