"""Depth metrics and scalings against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from endodepth.evaluation.metrics import (
    METRIC_NAMES,
    abs_rel,
    delta,
    depth_errors,
    depth_scaling_scale,
    median_scale,
    rmse,
    rmse_log,
    scaled_depth_errors,
    sq_rel,
)
from endodepth.learning.layers import DepthScaling

PRED = np.array([1.0, 2.0, 3.0, 4.0])
GT = np.array([1.0, 1.0, 4.0, 2.0])
# ratios max(y / y*, y* / y): 1, 2, 4/3, 2

PRED_MAP = np.array([[2.0, 4.0], [5.0, 10.0]])
SPARSE = np.array([[1.0, 0.0], [10.0, 5.0]])
MASK = np.array([[1.0, 0.0], [0.5, 1.0]])


def test_each_metric_by_hand():
    assert abs_rel(PRED, GT) == pytest.approx((0 + 1 + 0.25 + 1) / 4)
    assert sq_rel(PRED, GT) == pytest.approx((0 + 1 + 0.25 + 2) / 4)
    assert rmse(PRED, GT) == pytest.approx(math.sqrt((0 + 1 + 1 + 4) / 4))
    expected_log = math.sqrt((2 * math.log(2) ** 2 + math.log(0.75) ** 2) / 4)
    assert rmse_log(PRED, GT) == pytest.approx(expected_log)
    assert delta(PRED, GT, 1.25) == 0.25
    assert delta(PRED, GT, 1.25**2) == 0.5
    assert delta(PRED, GT, 1.25**3) == 0.5
    assert delta(PRED, GT, 2.0001) == 1.0


def test_depth_errors_has_the_stable_names():
    errors = depth_errors(PRED, GT)
    assert tuple(errors) == METRIC_NAMES
    assert METRIC_NAMES[4:] == ("delta_1.25", "delta_1.5625", "delta_1.953125")
    assert errors["delta_1.5625"] == 0.5 and errors["rmse_mm"] == pytest.approx(math.sqrt(1.5))


def test_median_scale_by_hand():
    assert median_scale(PRED, GT) == pytest.approx(1.5 / 2.5)


def test_depth_scaling_scale_is_the_mask_weighted_mean_ratio_of_eq_6():
    # (1 * 1/2 + 0.5 * 10/5 + 1 * 5/10) / (1 + 0.5 + 1)
    assert depth_scaling_scale(PRED_MAP, SPARSE, MASK) == pytest.approx(2.0 / 2.5)


def test_depth_scaling_scale_drops_shallow_points_like_the_released_code():
    # mean sparse depth (1 + 10 + 5) / 3; the point at 1 < 0.5 * 16 / 3 is dropped
    scale = depth_scaling_scale(PRED_MAP, SPARSE, MASK, min_relative_depth=0.5)
    assert scale == pytest.approx((0.5 * 2 + 1 * 0.5) / 1.5)


@pytest.mark.parametrize("min_relative_depth", [None, 0.5])
def test_depth_scaling_scale_agrees_with_the_training_layer(min_relative_depth):
    rng = np.random.default_rng(2)
    pred = rng.uniform(0.5, 2.0, (2, 1, 16, 20))
    sparse = np.where(rng.uniform(size=pred.shape) < 0.1, rng.uniform(5, 40, pred.shape), 0.0)
    mask = np.where(sparse > 0, rng.uniform(0.2, 1.0, pred.shape), 0.0)
    layer = DepthScaling(min_relative_depth=min_relative_depth)
    scales = layer.scale(*(torch.from_numpy(a) for a in (pred, sparse, mask)))
    for frame, expected in enumerate(scales.flatten().tolist()):
        ours = depth_scaling_scale(
            pred[frame, 0], sparse[frame, 0], mask[frame, 0], 1e-8, min_relative_depth
        )
        assert ours == pytest.approx(expected, rel=1e-12)


def test_scaled_depth_errors_with_depth_scaling_by_hand():
    errors = scaled_depth_errors(PRED_MAP, SPARSE, SPARSE > 0, "depth_scaling", mask=MASK)
    # scale 0.8 -> predictions 1.6, 4, 8 against 1, 10, 5: every relative error is 0.6
    assert errors["scale"] == pytest.approx(0.8)
    assert errors["abs_rel"] == pytest.approx(0.6)
    assert errors["n_valid"] == 3


def test_scaled_depth_errors_caps_both_depths():
    errors = scaled_depth_errors(
        PRED_MAP, SPARSE, SPARSE > 0, "depth_scaling", mask=MASK, max_depth=6.0
    )
    # 1.6, 4, 6 against 1, 6, 5
    assert errors["abs_rel"] == pytest.approx((0.6 + 2 / 6 + 1 / 5) / 3)


@pytest.mark.parametrize("scaling", ["depth_scaling", "median"])
def test_a_prediction_off_by_a_global_scale_scores_perfectly(scaling):
    truth = np.random.default_rng(0).uniform(5.0, 50.0, (8, 10))
    errors = scaled_depth_errors(truth / 3.0, truth, np.ones_like(truth, dtype=bool), scaling)
    assert errors["scale"] == pytest.approx(3.0)
    assert errors["abs_rel"] == pytest.approx(0.0, abs=1e-8)  # epsilon of eq. 6
    assert errors["rmse_mm"] == pytest.approx(0.0, abs=1e-7)
    assert errors["delta_1.25"] == 1.0


def test_dense_truth_scored_with_the_scale_from_the_sparse_positions():
    truth = np.array([[10.0, 20.0], [30.0, 40.0]])
    pred = np.array([[1.0, 2.0], [3.0, 8.0]])  # right up to scale 10 except the last pixel
    sparse_truth = np.array([[10.0, 0.0], [30.0, 0.0]])  # true depth where SfM has points
    errors = scaled_depth_errors(
        pred,
        truth,
        np.ones((2, 2), dtype=bool),
        "depth_scaling",
        mask=sparse_truth > 0,
        scale_reference=sparse_truth,
    )
    # scale 10 from the two sparse pixels; scored on all four: 10, 20, 30, 80 against truth
    assert errors["scale"] == pytest.approx(10.0)
    assert errors["abs_rel"] == pytest.approx((40 / 40) / 4)
    assert errors["rmse_mm"] == pytest.approx(math.sqrt(40**2 / 4))
    assert errors["n_valid"] == 4


def test_bad_input_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="non-empty"):
        abs_rel(PRED, GT[:3])
    with pytest.raises(ValueError, match="unknown scaling"):
        scaled_depth_errors(PRED_MAP, SPARSE, SPARSE > 0, "mean")
    with pytest.raises(ValueError, match="no valid positions"):
        scaled_depth_errors(PRED_MAP, SPARSE, np.zeros((2, 2), dtype=bool), "median")
    with pytest.raises(ValueError, match="positive mask weight"):
        depth_scaling_scale(PRED_MAP, SPARSE, np.zeros((2, 2)))
