"""The fold evaluations (paper, "Experiment Setup"): against SfM, against dense truth, against CT.

Each evaluation returns a tidy per-frame table with the columns of ``FRAME_COLUMNS``
(``evaluation`` is ``sfm``, ``dense_truth``, ``sparse_truth`` or ``ct``; ``scaling`` says how
the prediction's global scale was set); :func:`summarise` turns the per-frame tables of a fold into ``eval.csv``.

Coordinates: predictions live on the training grid of the video's sparse data. Landmarks are
picked on the raw (distorted) video frame; they reach the training grid through the video's
:class:`endodepth.grid.GridMapping` (``sparse/grid.json``: the calibration's undistortion, then
the crop and resize of the sparse_data stage). Dense truth (synthetic data) is resampled to the
training grid through the same mapping, nearest-neighbour, so that each training pixel gets the
true depth of the ray its image shows.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pandas as pd

from endodepth.evaluation.ct import (
    MIN_FRAME_LANDMARKS,
    CtFrameResult,
    CtOptions,
    evaluate_frame,
    frame_summary,
    pixels_inside,
)
from endodepth.evaluation.imlop import ImlopOptions, Surface
from endodepth.evaluation.metrics import scaled_depth_errors
from endodepth.evaluation.prediction import PredictionOptions
from endodepth.geometry import invert, pixel_grid
from endodepth.grid import GridMapping
from endodepth.options import StageOptions
from endodepth.synthetic.truth import read_truth
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "DenseTruthOptions",
    "FRAME_COLUMNS",
    "SUMMARY_COLUMNS",
    "ct_evaluation",
    "dense_truth_evaluation",
    "landmarks_to_training_grid",
    "load_truth_on_grid",
    "sfm_evaluation",
    "sfm_reference_evaluation",
    "sparse_truth_evaluation",
    "summarise",
    "truth_to_training_grid",
]

log = logging.getLogger(__name__)

FRAME_COLUMNS = ["video", "frame", "evaluation", "scaling", "metric", "value"]
SUMMARY_COLUMNS = [
    "fold",
    "method",
    "evaluation",
    "scaling",
    "metric",
    "mean",
    "std",
    "median",
    "n",
]
SCALINGS = ("depth_scaling", "median")
SFM_METRICS = ("abs_rel", "rmse_log", "delta_1.25", "delta_1.5625", "delta_1.953125")
MIN_DEPTH = 1e-6


def rows(video: str, frame: int, evaluation: str, scaling: str, values: dict) -> list[tuple]:
    return [(video, frame, evaluation, scaling, name, float(v)) for name, v in values.items()]


def positive(depth: np.ndarray) -> np.ndarray:
    """Predictions as depths: a linear output can dip below zero where the net is unsure."""
    return np.maximum(depth, MIN_DEPTH)


def sfm_evaluation(
    name: str,
    depth: np.ndarray,
    video: SparseVideo,
    prediction: PredictionOptions,
) -> pd.DataFrame:
    """Paper Table I: prediction vs the sparse SfM depth of every registered frame.

    ``depth: (N, H, W)`` predictions of the N registered frames of ``video``. The scale is
    set per frame by the Depth Scaling layer (eq. 6, soft mask as M, ``prediction.epsilon``
    and ``prediction.min_relative_depth``) or by the median ratio; the metrics are scored at
    the frame's valid sparse positions.
    """
    table = []
    for j in range(len(video)):
        sparse = video.sparse_depth(j)
        valid = sparse > 0
        if not valid.any():
            continue
        for scaling in SCALINGS:
            errors = scaled_depth_errors(
                positive(depth[j]),
                sparse,
                valid,
                scaling,
                mask=video.soft_mask(j),
                epsilon=prediction.epsilon,
                min_relative_depth=prediction.min_relative_depth,
            )
            values = {m: errors[m] for m in SFM_METRICS} | {"n_valid": errors["n_valid"]}
            table += rows(name, int(video.frame_index[j]), "sfm", scaling, values)
    return pd.DataFrame(table, columns=FRAME_COLUMNS)


def truth_to_training_grid(raw_depth: np.ndarray, grid: GridMapping) -> np.ndarray:
    """Resample raw-grid maps ``(N, H_raw, W_raw)`` to the training grid ``(N, H, W)``."""
    raw = grid.raw_from_network(pixel_grid(grid.height, grid.width).reshape(-1, 2))
    map_u = raw[:, 0].reshape(grid.height, grid.width).astype(np.float32)
    map_v = raw[:, 1].reshape(grid.height, grid.width).astype(np.float32)
    return np.stack(
        [cv2.remap(d, map_u, map_v, cv2.INTER_NEAREST, borderValue=0.0) for d in raw_depth]
    )


@dataclass(frozen=True)
class DenseTruthOptions(StageOptions):
    """The evaluation against dense true depth (config section ``evaluation.dense_truth``, see
    the schema): ``max_depth_mm`` caps both scaled prediction and truth, ``None`` leaves them."""

    section: ClassVar[str] = "evaluation.dense_truth"

    max_depth_mm: float | None = None


def dense_truth_evaluation(
    name: str,
    depth: np.ndarray,
    video: SparseVideo,
    true_depth: np.ndarray,
    options: DenseTruthOptions,
    prediction: PredictionOptions,
) -> pd.DataFrame:
    """Synthetic data only: prediction vs the true dense depth inside the field of view.

    ``true_depth: (N, H, W)`` mm on the training grid, for the registered frames. Scalings:
    ``depth_scaling`` (eq. 6 against the true depth at the frame's sparse points, so that the
    scale comes from the same positions SfM gives) and ``median`` (over the field of view, as
    peers report). The Depth Scaling uses ``prediction.epsilon`` and every sparse point.
    """
    table = []
    for j in range(len(video)):
        valid = video.mask & (true_depth[j] > 0)
        if not valid.any():
            continue
        at_sparse_points = np.where(video.sparse_depth(j) > 0, true_depth[j], 0.0)
        for scaling in SCALINGS:
            if scaling == "depth_scaling" and not np.any(at_sparse_points > 0):
                continue
            errors = scaled_depth_errors(
                positive(depth[j]),
                true_depth[j],
                valid,
                scaling,
                mask=video.soft_mask(j) * (at_sparse_points > 0),
                scale_reference=at_sparse_points,
                max_depth=options.max_depth_mm,
                epsilon=prediction.epsilon,
            )
            table += rows(name, int(video.frame_index[j]), "dense_truth", scaling, errors)
    return pd.DataFrame(table, columns=FRAME_COLUMNS)


def sparse_truth_evaluation(
    name: str,
    depth: np.ndarray,
    video: SparseVideo,
    true_depth: np.ndarray,
    prediction: PredictionOptions,
) -> pd.DataFrame:
    """Synthetic data only: ``depth: (N, H, W)`` vs the true depth at the frame's sparse SfM
    points only, where the SfM depth itself can be scored too (:func:`sfm_reference_evaluation`).

    The scalings and their options are those of :func:`dense_truth_evaluation`; ``median`` is
    the median ratio over the sparse points.
    """
    table = []
    for j in range(len(video)):
        at_sparse_points = np.where(video.sparse_depth(j) > 0, true_depth[j], 0.0)
        valid = at_sparse_points > 0
        if not valid.any():
            continue
        for scaling in SCALINGS:
            errors = scaled_depth_errors(
                positive(depth[j]),
                true_depth[j],
                valid,
                scaling,
                mask=video.soft_mask(j) * valid,
                scale_reference=at_sparse_points,
                epsilon=prediction.epsilon,
            )
            table += rows(name, int(video.frame_index[j]), "sparse_truth", scaling, errors)
    return pd.DataFrame(table, columns=FRAME_COLUMNS)


def sfm_reference_evaluation(
    name: str, video: SparseVideo, true_depth: np.ndarray, prediction: PredictionOptions
) -> pd.DataFrame:
    """The reference row of Table I (method ``sfm``): the sparse SfM depth itself scored as a
    prediction by :func:`sparse_truth_evaluation`, with its scale set the same way."""
    sfm_depth = np.stack([video.sparse_depth(j) for j in range(len(video))])
    return sparse_truth_evaluation(name, sfm_depth, video, true_depth, prediction)


def load_truth_on_grid(
    folder: str | Path, grid: GridMapping, frames: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Synthetic truth of video ``frames``: depth ``(N, H, W)`` mm on the training grid and
    ``cam_from_world (N, 4, 4)``."""
    truth = read_truth(folder)
    return truth_to_training_grid(truth.depth[frames], grid), truth.cam_from_world[frames]


def landmarks_to_training_grid(raw_uv: np.ndarray, grid: GridMapping) -> np.ndarray:
    """Landmark pixels ``(L, 2)`` picked on the raw video frame -> training-grid pixels."""
    return grid.network_from_raw(raw_uv)


def landmarks_in_frame(
    name: str, frame: int, picks: pd.DataFrame, pixels: np.ndarray, shape: tuple[int, int]
) -> tuple[pd.DataFrame | None, np.ndarray]:
    """The landmarks ``picks`` of ``frame`` whose network pixels ``pixels: (L, 2)`` fall inside
    the network's frame of ``shape`` ``(H, W)``, with their pixels; ``None`` where fewer than
    :data:`MIN_FRAME_LANDMARKS` are left. Leaving out and skipping are logged."""
    height, width = shape
    inside = pixels_inside(pixels, shape)
    if not inside.all():
        log.warning(
            "%s frame %d: landmark(s) %s outside the network's %dx%d frame (cropped away); left out",
            name,
            frame,
            picks["landmark"].to_numpy()[~inside].tolist(),
            width,
            height,
        )
    if inside.sum() < MIN_FRAME_LANDMARKS:
        log.warning(
            "%s frame %d: %d landmark(s) inside the frame, the similarity fit needs %d; skipped",
            name,
            frame,
            inside.sum(),
            MIN_FRAME_LANDMARKS,
        )
        return None, pixels
    return picks[inside], pixels[inside]


def ct_evaluation(
    name: str,
    depth: np.ndarray,
    video: SparseVideo,
    grid: GridMapping,
    surface: Surface,
    landmarks: pd.DataFrame,
    options: CtOptions,
    imlop: ImlopOptions,
    truth: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[pd.DataFrame, dict[int, CtFrameResult]]:
    """Paper Fig. 4: register each landmark frame's prediction to the CT surface (IMLOP).

    ``landmarks`` has columns ``frame, landmark, u, v, x_mm, y_mm, z_mm`` (raw-frame pixels).
    Frames that SfM did not register have no prediction here and are logged and skipped. A
    landmark outside the network's frame (a raw frame of another aspect ratio is cropped to it)
    is left out, and a frame left with fewer than :data:`MIN_FRAME_LANDMARKS` is skipped, both
    logged. ``truth``: synthetic ``(true_depth: (N, H, W) mm on the training grid, cam_from_world:
    (N, 4, 4))`` of the registered frames, for the true target registration error.
    Returns the per-frame table and the registration of each frame.
    """
    position = {int(frame): j for j, frame in enumerate(video.frame_index)}
    table, results = [], {}
    for frame, picks in landmarks.groupby("frame"):
        j = position.get(int(frame))
        if j is None:
            log.warning("%s: landmark frame %d was not registered by SfM; skipped", name, frame)
            continue
        pixels = landmarks_to_training_grid(picks[["u", "v"]].to_numpy(np.float64), grid)
        picks, pixels = landmarks_in_frame(name, int(frame), picks, pixels, video.mask.shape)
        if picks is None:
            continue
        frame_truth = None if truth is None else (truth[0][j], invert(truth[1][j]))
        result = evaluate_frame(
            positive(depth[j]),
            video.K,
            surface,
            pixels,
            picks[["x_mm", "y_mm", "z_mm"]].to_numpy(np.float64),
            valid=video.mask,
            n_points=options.n_points,
            seed=options.seed + int(frame),
            options=imlop,
            truth=frame_truth,
            leave_one_out=options.landmark_leave_one_out,
        )
        alignment = result.alignment
        if alignment.left_out is not None:
            log.info(
                "%s frame %d: landmark %d left out of the initial alignment (cloud to CT surface: "
                "median %.2f mm without it, %.2f mm with it)",
                name,
                frame,
                int(picks["landmark"].iloc[alignment.left_out]),
                alignment.median_distance_mm,
                alignment.median_distance_all_mm,
            )
        values = {k: v for k, v in frame_summary(result).items() if v is not None}
        table += rows(name, int(frame), "ct", "similarity", values)
        results[int(frame)] = result
        log.info("%s frame %d: residual %.3f mm", name, frame, result.residual_mm)
    return pd.DataFrame(table, columns=FRAME_COLUMNS), results


def summarise(per_frame: pd.DataFrame, fold: str, method: str) -> pd.DataFrame:
    """``eval.csv``: one row per (evaluation, scaling, metric): mean, std, median, n frames."""
    groups = per_frame.groupby(["evaluation", "scaling", "metric"], sort=True)["value"]
    summary = groups.agg(["mean", "std", "median", "count"]).reset_index()
    summary = summary.rename(columns={"count": "n"})
    summary.insert(0, "method", method)
    summary.insert(0, "fold", fold)
    return summary[SUMMARY_COLUMNS]
