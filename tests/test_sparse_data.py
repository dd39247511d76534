"""Sparse-form data: crop/resize intrinsics, soft mask (eq. 5), projections, Parquet round trip."""

import numpy as np
import pandas as pd
import pytest
import torch
from kornia.geometry.camera.perspective import project_points as kornia_project

from endodepth.geometry import make_pose, transform
from endodepth.grid import crop_intrinsics
from endodepth.training_data.sparse_data import (
    SparseDataOptions,
    build_sparse_video,
    crop_box,
    project_visible_points,
    resize_frame,
    soft_mask_weights,
    sparse_statistics,
)
from endodepth.training_data.sparse_video import load_sparse_video, save_sparse_video

K_FULL = np.array([[150.0, 0.0, 121.3], [0.0, 151.0, 98.6], [0.0, 0.0, 1.0]])


def circle_mask(height=200, width=240, centre=(120.0, 100.0), radius=90.0):
    v, u = np.mgrid[0:height, 0:width]
    return np.hypot(u - centre[0], v - centre[1]) <= radius


def test_soft_mask_formula():
    counts = np.array([1, 5, 10])
    sigma = counts.mean()
    expected = [1 - np.exp(-1 / sigma), 1 - np.exp(-5 / sigma), 1 - np.exp(-10 / sigma)]
    np.testing.assert_allclose(soft_mask_weights(counts), expected)
    np.testing.assert_allclose(soft_mask_weights(counts, sigma=5.0)[1], 1 - np.exp(-1.0))
    with pytest.raises(ValueError, match="positive"):
        soft_mask_weights(np.zeros(3))


def test_crop_box_holds_the_view_at_the_training_aspect():
    mask = circle_mask()
    box = crop_box(mask, 96, 128)
    assert box.width * 96 == pytest.approx(box.height * 128, abs=128)
    rows, cols = np.nonzero(mask)
    assert box.x0 <= cols.min() and cols.max() < box.x0 + box.width
    assert box.y0 <= rows.min() and rows.max() < box.y0 + box.height


def test_crop_intrinsics_follow_cv2_resize():
    """A bright dot at a projected point lands, after crop + cv2.resize, at the new projection."""
    box = crop_box(circle_mask(), 96, 128)
    point_cam = np.array([[2.0, -1.5, 30.0]])
    u, v = point_cam[0, :2] / point_cam[0, 2] * np.diag(K_FULL)[:2] + K_FULL[:2, 2]
    grid_v, grid_u = np.mgrid[0:200, 0:240]
    dot = np.exp(-((grid_u - u) ** 2 + (grid_v - v) ** 2) / (2 * 3.0**2))
    image = np.repeat(dot[..., None], 3, axis=-1).astype(np.float32)
    small = resize_frame(image, box, 96, 128)[..., 0].astype(np.float64)
    small_v, small_u = np.mgrid[0:96, 0:128]
    centroid = np.array([(small * small_u).sum(), (small * small_v).sum()]) / small.sum()
    K_small = crop_intrinsics(K_FULL, box, 96, 128)
    expected = point_cam[0, :2] / point_cam[0, 2] * np.diag(K_small)[:2] + K_small[:2, 2]
    np.testing.assert_allclose(centroid, expected, atol=0.05)


def test_projection_keeps_visible_points_inside_image_and_mask():
    mask = np.zeros((96, 128), bool)
    mask[10:90, 10:120] = True
    K = crop_intrinsics(K_FULL, crop_box(circle_mask(), 96, 128), 96, 128)
    xyz = np.array([[0.0, 0.0, 20.0], [0.0, 0.0, -20.0], [100.0, 0.0, 20.0], [0.5, 0.2, 25.0]])
    visibility = pd.DataFrame({"frame_pos": [0, 0, 0, 1], "point_row": [0, 1, 2, 3]})
    visibility["point"] = visibility["point_row"] + 10
    poses = np.stack([np.eye(4), make_pose(np.eye(3), [0.1, 0.0, 0.0])])
    table = project_visible_points(xyz, visibility, poses, K, mask)
    assert table["point"].tolist() == [10, 13]
    cam = transform(poses[1], xyz[3:4])
    expected = kornia_project(torch.from_numpy(cam), torch.from_numpy(K)).numpy()
    np.testing.assert_allclose(table[["u", "v"]].to_numpy()[1], expected[0])
    assert table["depth"].tolist() == pytest.approx([20.0, 25.0])


def plane_scene(frames: int = 6):
    """Points on a textured plane z = 40 seen by a camera sliding along x."""
    rng = np.random.default_rng(5)
    xyz = np.c_[rng.uniform(-15, 15, (300, 2)), np.full(300, 40.0)]
    poses = np.stack([make_pose(np.eye(3), [-0.8 * j, 0.1 * j, 0.0]) for j in range(frames)])
    points = pd.DataFrame({"point": np.arange(300) * 2, "x": xyz[:, 0], "y": xyz[:, 1]})
    points = points.assign(z=xyz[:, 2], track_length=rng.integers(2, 12, 300))
    visibility = pd.DataFrame(
        {"frame_pos": np.repeat(np.arange(frames), 300), "point": np.tile(points["point"], frames)}
    )
    images = rng.integers(0, 255, (frames, 200, 240, 3), dtype=np.uint8)
    return images, poses, points, visibility


@pytest.mark.parametrize("soft_mask", ["soft", "binary"])
def test_sparse_video_maps_and_parquet_round_trip(tmp_path, soft_mask):
    images, poses, points, visibility = plane_scene()
    video = build_sparse_video(
        read_image=lambda j: images[j],
        fov_mask=circle_mask(),
        K=K_FULL,
        frame_index=np.arange(6) * 3,
        cam_from_world=poses,
        points=points,
        visibility=visibility,
        options=SparseDataOptions(height=96, width=128, soft_mask=soft_mask),
        divisor=32,
    )
    assert video.images.shape == (6, 96, 128, 3)
    weights = video.points["weight"].to_numpy()
    if soft_mask == "soft":
        np.testing.assert_allclose(weights, soft_mask_weights(points["track_length"].to_numpy()))
    else:
        assert (weights == 1).all()
    save_sparse_video(tmp_path / "sparse", video)
    loaded = load_sparse_video(tmp_path / "sparse")
    np.testing.assert_allclose(loaded.cam_from_world, video.cam_from_world, atol=1e-12)
    np.testing.assert_allclose(loaded.K, video.K)
    pd.testing.assert_frame_equal(loaded.observations, video.observations)
    pd.testing.assert_frame_equal(loaded.points, video.points)
    np.testing.assert_array_equal(loaded.images, video.images)
    np.testing.assert_array_equal(loaded.mask, video.mask)
    # the sparse flow of frame 1 -> 4 against a float64 second formulation (rounded pixels)
    flow = loaded.sparse_flow(1, 4)
    obs = loaded.observations[loaded.observations["frame_pos"] == 1]
    xyz = points.set_index("point").loc[obs["point"], ["x", "y", "z"]].to_numpy()
    cam_k = transform(poses[4], xyz)
    uv_k = cam_k[:, :2] / cam_k[:, 2:] * np.diag(video.K)[:2] + video.K[:2, 2]
    expected = (uv_k - obs[["u", "v"]].to_numpy()) / [128, 96]
    pixel_u, pixel_v = np.rint(obs["u"]).astype(int), np.rint(obs["v"]).astype(int)
    np.testing.assert_allclose(flow[:, pixel_v, pixel_u].T, expected, atol=1e-6)
    assert loaded.sparse_depth(1)[pixel_v, pixel_u] == pytest.approx(obs["depth"], rel=1e-6)
    assert loaded.mask[loaded.sparse_depth(1) > 0].all()


def test_statistics_count_points_and_valid_pixels():
    images, poses, points, visibility = plane_scene(3)
    video = build_sparse_video(
        lambda j: images[j],
        circle_mask(),
        K_FULL,
        np.arange(3),
        poses,
        points,
        visibility,
        SparseDataOptions(height=64, width=96),
        32,
    )
    stats = sparse_statistics(video, sfm_points=400)
    per_frame = video.observations.groupby("frame_pos").size()
    assert stats["sfm_points"] == 400 and stats["points"] == 300
    assert stats["projected_points_per_image_mean"] == pytest.approx(per_frame.mean())
    depth = np.stack([video.sparse_depth(j) for j in range(3)])
    assert stats["valid_pixels_percent_mean"] == pytest.approx(100 * (depth > 0).mean())


def test_training_resolution_must_be_a_multiple_of_32():
    images, poses, points, visibility = plane_scene(2)
    with pytest.raises(ValueError, match="multiple of 32"):
        build_sparse_video(
            lambda j: images[j],
            circle_mask(),
            K_FULL,
            np.arange(2),
            poses,
            points,
            visibility,
            SparseDataOptions(height=100, width=128),
            32,
        )
