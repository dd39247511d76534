"""Depth prediction for the SfM-registered frames of a video's sparse data, for the evaluation.

The network predicts depth up to a global scale (Z'). Predictions of one video are stored once,
in one ``.npz``: ``depth (N, H, W)`` float32 (as the network gives it), ``frame (N,)`` the video
frame indices, ``frame_pos (N,)`` the registered-frame positions, and ``scale (N,)``, the Depth
Scaling factor of eq. 6 against each frame's sparse SfM depth (``Z = scale * Z'`` is then in SfM
units). The network's forward pass is the application phase's
(:func:`endodepth.inference.predict_depths`); the frames are already on the network grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from endodepth.atomic import atomic_path
from endodepth.evaluation.metrics import depth_scaling_scale
from endodepth.inference import predict_depths
from endodepth.learning.model import FCDenseNet
from endodepth.options import StageOptions
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "PredictionOptions",
    "load_predictions",
    "predict_video",
]


@dataclass(frozen=True)
class PredictionOptions(StageOptions):
    """Prediction and the Depth Scaling (eq. 6) of predictions against sparse SfM depth (config
    section ``evaluation.prediction``, see the schema).

    ``min_relative_depth``: ``None`` (the paper) lets every sparse point set the scale; a
    fraction (the authors' code: 0.5) keeps only points deeper than that fraction of the
    frame's mean sparse depth.
    """

    section: ClassVar[str] = "evaluation.prediction"

    batch_size: int = 8
    epsilon: float = 1e-8
    min_relative_depth: float | None = None


def sfm_scales(depth: np.ndarray, video: SparseVideo, options: PredictionOptions) -> np.ndarray:
    """Depth Scaling factor (eq. 6) ``(N,)`` of each frame of ``depth: (N, H, W)`` against its
    sparse depth and soft mask."""
    return np.array(
        [
            depth_scaling_scale(
                depth[j],
                video.sparse_depth(j),
                video.soft_mask(j),
                options.epsilon,
                options.min_relative_depth,
            )
            for j in range(len(video))
        ]
    )


def predict_video(
    model: FCDenseNet,
    video: SparseVideo,
    output: str | Path,
    options: PredictionOptions,
    device: str = "cpu",
) -> None:
    """Predict every registered frame of ``video`` and write the predictions ``.npz``."""
    depth = predict_depths(model, video.images, options.batch_size, device)
    with atomic_path(output) as path:
        np.savez_compressed(
            path,
            depth=depth,
            frame=video.frame_index,
            frame_pos=np.arange(len(video)),
            scale=sfm_scales(depth, video, options),
        )


def load_predictions(path: str | Path) -> dict[str, np.ndarray]:
    """Read a predictions ``.npz`` written by :func:`predict_video`."""
    with np.load(path) as data:
        return {key: data[key] for key in ["depth", "frame", "frame_pos", "scale"]}
