"""The sparse-form maps (paper eqs. 3-5) against OpenCV projections, and the on-disk round trip."""

from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from endodepth.geometry import make_pose, project, transform
from endodepth.training_data.sparse_video import SparseVideo, load_sparse_video, save_sparse_video

H, W = 48, 64
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])


@pytest.fixture
def video() -> SparseVideo:
    rng = np.random.default_rng(0)
    cam_from_world = np.stack(
        [
            make_pose(Rotation.from_rotvec(rng.normal(size=3) * 0.05).as_matrix(), [0, 0, -i])
            for i in range(3)
        ]
    )
    world = rng.uniform([-8, -6, 10], [8, 6, 30], (300, 3))
    rows = []
    for j, pose in enumerate(cam_from_world):
        uv, z = project(transform(pose, world), K)
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
        for n in np.flatnonzero(inside & (z > 0)):
            rows.append((j, 1000 + n, uv[n, 0], uv[n, 1], z[n]))
    points = pd.DataFrame(world, columns=["x", "y", "z"])
    points.insert(0, "point", np.arange(1000, 1300))
    points["track_length"] = 3
    points["weight"] = rng.uniform(0.2, 1.0, 300)
    return SparseVideo(
        images=rng.integers(0, 255, (3, H, W, 3), dtype=np.uint8),
        mask=np.ones((H, W), dtype=bool),
        K=K,
        frame_index=np.array([4, 7, 9]),
        cam_from_world=cam_from_world,
        points=points,
        observations=pd.DataFrame(rows, columns=["frame_pos", "point", "u", "v", "depth"]),
    )


def opencv_uv(video: SparseVideo, frame: int, world: np.ndarray) -> np.ndarray:
    pose = video.cam_from_world[frame]
    rvec, _ = cv2.Rodrigues(pose[:3, :3])
    return cv2.projectPoints(world, rvec, pose[:3, 3], K, None)[0][:, 0]


def reference_maps(video: SparseVideo, j: int, k: int):
    """Eqs. 3-5 pixel by pixel: the nearest point wins a pixel; projections by OpenCV."""
    depth, weight, flow = np.zeros((H, W)), np.zeros((H, W)), np.zeros((2, H, W))
    points = video.points.set_index("point")
    obs = video.observations[video.observations["frame_pos"] == j]
    for row in obs.sort_values("depth", ascending=False).itertuples():
        u, v = int(np.rint(row.u)), int(np.rint(row.v))
        world = points.loc[[row.point], ["x", "y", "z"]].to_numpy()
        depth[v, u] = row.depth
        weight[v, u] = points.loc[row.point, "weight"]
        flow[:, v, u] = (opencv_uv(video, k, world) - opencv_uv(video, j, world))[0] / [W, H]
    return depth, weight, flow


@pytest.mark.parametrize(("j", "k"), [(0, 2), (1, 0), (2, 1)])
def test_sparse_maps_match_reference(video, j, k):
    depth, weight, flow = reference_maps(video, j, k)
    assert np.count_nonzero(depth) > 100
    np.testing.assert_allclose(video.sparse_depth(j), depth, rtol=1e-6)
    np.testing.assert_allclose(video.soft_mask(j), weight, rtol=1e-6)
    np.testing.assert_allclose(video.sparse_flow(j, k), flow, atol=1e-6)


def test_round_trip(tmp_path, video):
    save_sparse_video(tmp_path / "sparse", video)
    loaded = load_sparse_video(tmp_path / "sparse")
    np.testing.assert_array_equal(loaded.images, video.images)
    np.testing.assert_allclose(loaded.cam_from_world, video.cam_from_world, atol=1e-12)
    np.testing.assert_allclose(loaded.K, K)
    for j, k in [(0, 1), (2, 0)]:
        np.testing.assert_allclose(loaded.sparse_flow(j, k), video.sparse_flow(j, k), atol=1e-6)
        np.testing.assert_array_equal(loaded.sparse_depth(j), video.sparse_depth(j))


def test_missing_files_are_named(tmp_path):
    (tmp_path / "sparse").mkdir()
    with pytest.raises(FileNotFoundError, match="missing camera.json"):
        load_sparse_video(tmp_path / "sparse")


def test_sparse_flow_mask_drops_points_behind_the_other_camera(video):
    forward = video.cam_from_world.copy()
    forward[2] = make_pose(np.eye(3), [0.0, 0.0, -20.0])  # camera 2 at world z = 20
    moved = replace(video, cam_from_world=forward)
    depth, weight, flow = reference_maps(moved, 0, 2)
    points = moved.points.set_index("point")
    behind = 0
    expected = np.zeros_like(weight)
    for row in moved.observations[moved.observations["frame_pos"] == 0].itertuples():
        u, v = int(np.rint(row.u)), int(np.rint(row.v))
        if depth[v, u] != row.depth:
            continue  # another, nearer point holds this pixel
        z_k = points.loc[row.point, "z"] - 20.0
        behind += z_k <= 0
        if z_k > 0 and np.abs(flow[:, v, u]).max() <= 1.0:
            expected[v, u] = weight[v, u]
    assert behind > 50
    np.testing.assert_allclose(moved.sparse_flow_mask(0, 2), expected, rtol=1e-6)
    np.testing.assert_allclose(video.sparse_flow_mask(0, 1), video.soft_mask(0), rtol=1e-6)


def test_segments_round_trip_and_split_into_videos_of_their_own_frames(tmp_path, video):
    segmented = replace(video, segment=np.array([0, 1, 1]))
    save_sparse_video(tmp_path / "sparse", segmented)
    loaded = load_sparse_video(tmp_path / "sparse")
    np.testing.assert_array_equal(loaded.segment, [0, 1, 1])
    first, second = loaded.segment_videos()
    np.testing.assert_array_equal(first.frame_index, [4])
    np.testing.assert_array_equal(second.frame_index, [7, 9])
    np.testing.assert_array_equal(second.images, video.images[1:])
    np.testing.assert_allclose(second.cam_from_world, video.cam_from_world[1:], atol=1e-12)
    for j, k in [(0, 1), (1, 0)]:
        np.testing.assert_allclose(
            second.sparse_flow(j, k), video.sparse_flow(j + 1, k + 1), atol=1e-6
        )
        np.testing.assert_array_equal(second.soft_mask(j), video.soft_mask(j + 1))
    assert set(second.points["point"]) == set(video.observations.query("frame_pos > 0")["point"])
    assert video.segment_videos() == [video]
    assert (loaded.segment_count, video.segment_count) == (2, 1)
