"""Depth metrics and the scalings applied before them (paper, "Experiment Setup"; Table I).

The metrics take the depths at the valid positions only, ``pred, gt: (N,)`` (flatten with a
mask first), and follow the standard list (Eigen et al. 2014; monodepth2's
``compute_depth_errors``). The paper scores predictions rescaled by the Depth Scaling layer
(eq. 6) against the sparse SfM depth; peers use median scaling: both are here. Stable names of
the results are in ``METRIC_NAMES``; definitions in docs/evaluation.md.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = [
    "DELTA_THRESHOLDS",
    "METRIC_NAMES",
    "abs_rel",
    "delta",
    "depth_errors",
    "depth_scaling_scale",
    "median_scale",
    "rmse",
    "rmse_log",
    "scaled_depth_errors",
    "sq_rel",
]

DELTA_THRESHOLDS = (1.25, 1.25**2, 1.25**3)
"""Threshold accuracies sigma = 1.25, 1.25^2, 1.25^3 (paper, Table I)."""

METRIC_NAMES = (
    "abs_rel",
    "sq_rel",
    "rmse_mm",
    "rmse_log",
    *(f"delta_{threshold}" for threshold in DELTA_THRESHOLDS),
)
"""``abs_rel, sq_rel, rmse_mm, rmse_log, delta_1.25, delta_1.5625, delta_1.953125``."""


def _check(pred: np.ndarray, gt: np.ndarray) -> None:
    if pred.shape != gt.shape or pred.ndim != 1 or len(pred) == 0:
        raise ValueError(f"metrics need two non-empty (N,) arrays, got {pred.shape}, {gt.shape}")


def abs_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    """Absolute relative difference ``mean(|y - y*| / y*)`` (paper, Table I)."""
    _check(pred, gt)
    return float(np.mean(np.abs(pred - gt) / gt))


def sq_rel(pred: np.ndarray, gt: np.ndarray) -> float:
    """Squared relative difference ``mean((y - y*)^2 / y*)`` (units of depth)."""
    _check(pred, gt)
    return float(np.mean((pred - gt) ** 2 / gt))


def rmse(pred: np.ndarray, gt: np.ndarray) -> float:
    """Root mean squared error ``sqrt(mean((y - y*)^2))`` (units of depth, mm)."""
    _check(pred, gt)
    return float(np.sqrt(np.mean((pred - gt) ** 2)))


def rmse_log(pred: np.ndarray, gt: np.ndarray) -> float:
    """``sqrt(mean((ln y - ln y*)^2))``."""
    _check(pred, gt)
    return float(np.sqrt(np.mean((np.log(pred) - np.log(gt)) ** 2)))


def delta(pred: np.ndarray, gt: np.ndarray, threshold: float) -> float:
    """Threshold accuracy: fraction with ``max(y / y*, y* / y) < threshold`` (paper, Table I)."""
    _check(pred, gt)
    return float(np.mean(np.maximum(pred / gt, gt / pred) < threshold))


def depth_errors(pred: np.ndarray, gt: np.ndarray) -> dict[str, float]:
    """All metrics of ``METRIC_NAMES`` for ``pred, gt: (N,)`` positive depths."""
    errors = {
        "abs_rel": abs_rel(pred, gt),
        "sq_rel": sq_rel(pred, gt),
        "rmse_mm": rmse(pred, gt),
        "rmse_log": rmse_log(pred, gt),
    }
    for threshold in DELTA_THRESHOLDS:
        errors[f"delta_{threshold}"] = delta(pred, gt, threshold)
    return errors


def median_scale(pred: np.ndarray, gt: np.ndarray) -> float:
    """Median scaling factor ``median(y*) / median(y)`` over the valid positions ``(N,)``."""
    _check(pred, gt)
    return float(np.median(gt) / np.median(pred))


def depth_scaling_scale(
    pred: np.ndarray,
    sparse: np.ndarray,
    mask: np.ndarray,
    epsilon: float = 1e-8,
    min_relative_depth: float | None = None,
) -> float:
    """Scale of the Depth Scaling layer (paper, eq. 6): ``sum(M Z^s / (Z' + eps)) / sum(M)``.

    ``pred: (H, W)`` prediction ``Z'``, ``sparse: (H, W)`` sparse SfM depth ``Z^s``,
    ``mask: (H, W)`` sparse (soft) mask ``M``, zero where there is no sparse depth.
    ``min_relative_depth``, when not ``None``, keeps only sparse points deeper than that
    fraction of the mean depth of the frame's sparse points (``sparse > 0``), as the authors'
    released code does with 0.5 (the paper: ``None``, every point).
    """
    if not pred.shape == sparse.shape == mask.shape:
        raise ValueError(
            f"shapes differ: pred {pred.shape}, sparse {sparse.shape}, mask {mask.shape}"
        )
    weights = np.asarray(mask, dtype=np.float64)
    if min_relative_depth is not None:
        mean_depth = np.mean(sparse[sparse > 0]) if np.any(sparse > 0) else 0.0
        weights = weights * (sparse > min_relative_depth * mean_depth)
    total = np.sum(weights)
    if total <= 0:
        raise ValueError(
            "depth scaling needs at least one sparse point with a positive mask weight"
        )
    return float(np.sum(weights * sparse / (pred + epsilon)) / total)


def scaled_depth_errors(
    pred: np.ndarray,
    reference: np.ndarray,
    valid: np.ndarray,
    scaling: Literal["depth_scaling", "median"],
    mask: np.ndarray | None = None,
    scale_reference: np.ndarray | None = None,
    max_depth: float | None = None,
    epsilon: float = 1e-8,
    min_relative_depth: float | None = None,
) -> dict[str, float]:
    """Metrics of one frame after scaling, plus ``scale`` and ``n_valid``.

    ``pred: (H, W)`` prediction up to scale, ``reference: (H, W)`` sparse SfM depth or dense
    true depth, ``valid: (H, W)`` bool positions to score (valid sparse points, or the field of
    view; positions without a positive finite reference are dropped).

    ``scaling="depth_scaling"``: eq. 6 with ``scale_reference`` as ``Z^s`` (default
    ``reference``) and ``mask`` as ``M`` (default: ``valid`` where ``Z^s > 0``). For dense truth
    pass the true depth at the sparse positions (0 elsewhere) as ``scale_reference`` and the
    sparse soft mask as ``mask``. ``scaling="median"``: median ratio over the scored positions.
    ``max_depth`` caps both scaled prediction and reference (peers: 150 mm on SCARED).
    """
    valid = valid.astype(bool) & (reference > 0) & np.isfinite(reference)
    if not valid.any():
        raise ValueError("no valid positions to score in this frame")
    if scaling == "depth_scaling":
        sparse = reference if scale_reference is None else scale_reference
        sparse = np.where(np.isfinite(sparse) & (sparse > 0), sparse, 0.0)
        weights = (valid & (sparse > 0)).astype(np.float64) if mask is None else mask
        scale = depth_scaling_scale(pred, sparse, weights, epsilon, min_relative_depth)
    elif scaling == "median":
        scale = median_scale(pred[valid], reference[valid])
    else:
        raise ValueError(f"unknown scaling {scaling!r}: use 'depth_scaling' or 'median'")
    scaled, truth = scale * pred[valid], reference[valid]
    if max_depth is not None:
        scaled, truth = np.minimum(scaled, max_depth), np.minimum(truth, max_depth)
    return {**depth_errors(scaled, truth), "scale": scale, "n_valid": int(valid.sum())}
