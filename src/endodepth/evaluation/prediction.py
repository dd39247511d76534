"""Depth prediction for the frames of a video with a trained model (the paper's application phase).

The network predicts depth up to a global scale (Z'). Predictions of one video are stored once,
in one ``.npz``: ``depth (N, H, W)`` float32 (as the network gives it), ``frame (N,)`` the video
frame indices, ``frame_pos (N,)`` the registered-frame positions, and ``scale (N,)``, the Depth
Scaling factor of eq. 6 against each frame's sparse SfM depth (``Z = scale * Z'`` is then in SfM
units). Point clouds for a person to open are written on request (:func:`write_point_cloud`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import open3d as o3d
import torch

from endodepth.atomic import atomic_path
from endodepth.evaluation.metrics import depth_scaling_scale
from endodepth.geometry import backproject
from endodepth.learning.model import FCDenseNet, to_network_input
from endodepth.options import StageOptions
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "PredictionOptions",
    "load_predictions",
    "predict_depths",
    "predict_video",
    "write_point_cloud",
]

log = logging.getLogger(__name__)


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


@torch.inference_mode()
def predict_depths(
    model: FCDenseNet, images: np.ndarray, batch_size: int = 8, device: str = "cpu"
) -> np.ndarray:
    """Depth up to scale ``(N, H, W)`` float32 of frames ``images: (N, H, W, 3)`` uint8."""
    model = model.to(device).eval()
    depths, start = [], time.perf_counter()
    for first in range(0, len(images), batch_size):
        batch = to_network_input(np.ascontiguousarray(images[first : first + batch_size]))
        depths.append(model(batch.to(device))[:, 0].float().cpu().numpy())
        done = first + len(batch)
        if done == len(images) or (first // batch_size) % 10 == 9:
            rate = done / (time.perf_counter() - start)
            log.info("predicted %d/%d frames (%.1f frames/s)", done, len(images), rate)
    return np.concatenate(depths) if depths else np.zeros((0,) + images.shape[1:3], np.float32)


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


def write_point_cloud(
    path: str | Path, depth: np.ndarray, image: np.ndarray, mask: np.ndarray, K: np.ndarray
) -> None:
    """Coloured PLY of a scaled ``depth: (H, W)`` inside ``mask``, in the camera frame."""
    valid = mask & (depth > 0)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(backproject(depth, K)[valid])
    cloud.colors = o3d.utility.Vector3dVector(image[valid].astype(np.float64) / 255.0)
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise OSError(f"could not write point cloud {path}")
