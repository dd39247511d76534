"""Fold evaluation: grid mappings against OpenCV's projection, metrics against hand values."""

from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest

from endodepth.camera import Camera
from endodepth.evaluation.fold import (
    landmarks_to_training_grid,
    sfm_evaluation,
    sfm_reference_evaluation,
    sparse_truth_evaluation,
    summarise,
    truth_to_training_grid,
)
from endodepth.evaluation.prediction import PredictionOptions
from endodepth.grid import CropBox, GridMapping
from endodepth.training_data.sparse_video import SparseVideo

RAW_K = np.array([[180.0, 0.0, 161.0], [0.0, 182.0, 142.5], [0.0, 0.0, 1.0]])
DISTORTION = np.array([-0.28, 0.09, 0.001, -0.0005, 0.0])
UNDISTORTED_K = np.array([[150.0, 0.0, 160.0], [0.0, 150.0, 144.0], [0.0, 0.0, 1.0]])
# Crop x0 = 32, y0 = 40 of 256 x 192 pixels, resized to 128 x 96 (scale 0.5).
TRAIN_K = np.array(
    [
        [75.0, 0.0, (160.0 - 32 + 0.5) * 0.5 - 0.5],
        [0.0, 75.0, (144.0 - 40 + 0.5) * 0.5 - 0.5],
        [0, 0, 1],
    ]
)
GRID = GridMapping(
    raw=Camera(320, 288, 180.0, 182.0, 161.0, 142.5, tuple(DISTORTION)),
    undistorted=Camera.pinhole(UNDISTORTED_K, 320, 288),
    crop=CropBox(x0=32, y0=40, width=256, height=192),
    network=Camera.pinhole(TRAIN_K, 128, 96),
)


def raw_pixels_of(points_cam: np.ndarray) -> np.ndarray:
    zero = np.zeros(3)
    return cv2.projectPoints(points_cam, zero, zero, RAW_K, DISTORTION)[0][:, 0]


def test_landmarks_reach_the_training_pixel_of_their_ray():
    rng = np.random.default_rng(0)
    points = rng.uniform([-4, -3, 10], [4, 3, 20], (30, 3))
    expected = points[:, :2] / points[:, 2:] * np.diag(TRAIN_K)[:2] + TRAIN_K[:2, 2]
    mapped = landmarks_to_training_grid(raw_pixels_of(points), GRID)
    np.testing.assert_allclose(mapped, expected, atol=1e-4)


def test_truth_is_sampled_where_each_training_ray_meets_the_raw_image():
    v, u = np.mgrid[0:288, 0:320].astype(np.float32)
    resampled = truth_to_training_grid(np.stack([u, v]), GRID)
    tv, tu = np.mgrid[0:96, 0:128].astype(np.float64)
    rays = np.stack(
        [
            (tu - TRAIN_K[0, 2]) / TRAIN_K[0, 0],
            (tv - TRAIN_K[1, 2]) / TRAIN_K[1, 1],
            np.ones_like(tu),
        ],
        axis=-1,
    ).reshape(-1, 3)
    expected = raw_pixels_of(rays).reshape(96, 128, 2)
    inside = (expected[..., 0] > 1) & (expected[..., 0] < 318) & (expected[..., 1] > 1)
    inside &= expected[..., 1] < 286
    assert inside.mean() > 0.9
    for channel in range(2):
        error = np.abs(resampled[channel] - expected[..., channel])[inside]
        assert error.max() <= 0.5 + 1e-3


def tiny_video(depth: np.ndarray) -> SparseVideo:
    """Two frames whose sparse points sit on a known depth map."""
    height, width = depth.shape
    rng = np.random.default_rng(1)
    u, v = rng.integers(0, width, 40), rng.integers(0, height, 40)
    observations = pd.DataFrame(
        {
            "frame_pos": np.repeat([0, 1], 20),
            "point": np.arange(40),
            "u": u.astype(float),
            "v": v.astype(float),
            "depth": depth[v, u],
        }
    )
    points = pd.DataFrame(
        {"point": np.arange(40), "x": 0.0, "y": 0.0, "z": 1.0, "track_length": 3, "weight": 1.0}
    )
    return SparseVideo(
        images=np.zeros((2, height, width, 3), np.uint8),
        mask=np.ones((height, width), bool),
        K=np.eye(3),
        frame_index=np.array([3, 8]),
        cam_from_world=np.stack([np.eye(4)] * 2),
        points=points,
        observations=observations,
    )


def test_sfm_evaluation_of_a_prediction_right_up_to_scale_is_perfect():
    depth = np.random.default_rng(2).uniform(5, 40, (16, 24))
    video = tiny_video(depth)
    table = sfm_evaluation("v", np.stack([depth, depth]) / 7.0, video, PredictionOptions())
    values = table.set_index(["frame", "scaling", "metric"])["value"]
    for frame in [3, 8]:
        for scaling in ["depth_scaling", "median"]:
            assert values[(frame, scaling, "abs_rel")] == pytest.approx(0.0, abs=1e-6)
            assert values[(frame, scaling, "delta_1.25")] == 1.0


def test_sfm_evaluation_scores_each_sfm_segment_in_its_own_scale():
    """A video SfM split in two: each segment has its own world scale (here 40x apart), and the
    per-frame scaling scores a prediction right up to scale as perfect in both."""
    depth = np.random.default_rng(3).uniform(5, 40, (16, 24))
    video = tiny_video(depth)
    observations = video.observations.copy()
    observations.loc[observations.frame_pos == 1, "depth"] *= 40.0
    video = replace(video, observations=observations, segment=np.array([0, 1]))
    table = sfm_evaluation("v", np.stack([depth, depth]) / 7.0, video, PredictionOptions())
    values = table.set_index(["frame", "scaling", "metric"])["value"]
    for frame in [3, 8]:
        for scaling in ["depth_scaling", "median"]:
            assert values[(frame, scaling, "abs_rel")] == pytest.approx(0.0, abs=1e-6)


def test_sfm_evaluation_matches_hand_computed_abs_rel():
    depth = np.full((16, 24), 10.0)
    video = tiny_video(depth)
    prediction = np.full((2, 16, 24), 1.0)
    prediction[0, :8] = 2.0
    table = sfm_evaluation("v", prediction, video, PredictionOptions())
    first = table[(table.frame == 3) & (table.scaling == "depth_scaling")].set_index("metric")
    obs = video.observations[video.observations.frame_pos == 0]
    pixels = obs.drop_duplicates(["u", "v"])
    pred = prediction[0][pixels.v.astype(int), pixels.u.astype(int)]
    scale = np.mean(10.0 / pred)
    expected = np.mean(np.abs(scale * pred - 10.0) / 10.0)
    assert first.loc["abs_rel", "value"] == pytest.approx(expected)


def test_sparse_truth_scores_only_the_sparse_points_and_sfm_depth_true_up_to_scale_is_perfect():
    truth = np.random.default_rng(3).uniform(5, 40, (16, 24))
    video = tiny_video(truth / 3.0)  # SfM depth: the truth in SfM units
    true_depth = np.stack([truth, truth])
    reference = sfm_reference_evaluation("v", video, true_depth, PredictionOptions())
    values = reference.set_index(["frame", "scaling", "metric"])["value"]
    for j, frame in enumerate([3, 8]):
        points = np.count_nonzero(video.sparse_depth(j))
        for scaling in ["depth_scaling", "median"]:
            assert values[(frame, scaling, "abs_rel")] == pytest.approx(0.0, abs=1e-6)
            assert values[(frame, scaling, "scale")] == pytest.approx(3.0)
            assert values[(frame, scaling, "n_valid")] == points
    assert set(reference["evaluation"]) == {"sparse_truth"}
    # A prediction wrong away from the sparse points is still perfect there.
    wrong_elsewhere = np.full((2, 16, 24), 1e3)
    points = video.observations
    wrong_elsewhere[points.frame_pos, points.v.astype(int), points.u.astype(int)] = points.depth
    table = sparse_truth_evaluation("v", wrong_elsewhere, video, true_depth, PredictionOptions())
    assert table[table.metric == "abs_rel"]["value"].max() == pytest.approx(0.0, abs=1e-6)


def test_summarise_gives_mean_std_median_per_metric():
    per_frame = pd.DataFrame(
        {
            "video": "v",
            "frame": [0, 1, 2, 0, 1, 2],
            "evaluation": "ct",
            "scaling": "similarity",
            "metric": ["residual_mm"] * 3 + ["scale"] * 3,
            "value": [0.2, 0.4, 0.9, 1.0, 1.0, 1.3],
        }
    )
    summary = summarise(per_frame, "fold_p", "sfl+dcl").set_index("metric")
    assert summary.loc["residual_mm", "mean"] == pytest.approx(0.5)
    assert summary.loc["residual_mm", "std"] == pytest.approx(np.std([0.2, 0.4, 0.9], ddof=1))
    assert summary.loc["residual_mm", "median"] == pytest.approx(0.4)
    assert summary.loc["scale", "n"] == 3
    assert list(summary.columns[:2]) == ["fold", "method"]
