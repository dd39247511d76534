"""Sparse-form training data of one video (paper, "Training Data").

The undistorted frames are cropped to the field of view and downsampled to the training
resolution; the intrinsics follow (:func:`endodepth.grid.crop_intrinsics`), and :func:`network_grid` records the
crop as the :class:`endodepth.grid.GridMapping` of the video (``sparse/grid.json``). Each filtered SfM point gets the
sparse soft mask value of eq. 5, ``1 - exp(-n / sigma)`` with ``n`` the number of frames that
see it and ``sigma`` the mean of ``n`` over the points; every (smoothed) visible point is
projected (eqs. 1-2) into its frames and kept where it lands inside the image and the mask with
``z > 0``. The result is a :class:`endodepth.training_data.sparse_video.SparseVideo`, whose methods form the
sparse depth map (eq. 3), sparse flow map (eq. 4) and sparse soft mask (eq. 5) of any frame pair.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np
import pandas as pd

from endodepth.camera import Camera
from endodepth.geometry import project
from endodepth.grid import CropBox, GridMapping, crop_intrinsics
from endodepth.options import StageOptions
from endodepth.training_data.sparse_video import SparseVideo

__all__ = [
    "SparseDataOptions",
    "build_sparse_video",
    "crop_box",
    "network_grid",
    "project_visible_points",
    "resize_frame",
    "resize_mask",
    "soft_mask_weights",
    "sparse_statistics",
]


@dataclass(frozen=True)
class SparseDataOptions(StageOptions):
    """Options of :func:`build_sparse_video` (config section ``sparse_data``, see the schema)."""

    section: ClassVar[str] = "sparse_data"

    height: int = 96
    width: int = 128
    soft_mask: str = "soft"
    count: str = "track"


def crop_box(mask: np.ndarray, height: int, width: int) -> CropBox:
    """The smallest box around ``mask: (H, W)`` bool with the aspect ratio ``width / height``.

    The bounding box of the valid pixels is grown about its centre to the target aspect ratio
    and shifted (then, if still too large, clipped) to stay inside the image.
    """
    rows, columns = np.nonzero(mask)
    if len(rows) == 0:
        raise ValueError("the field-of-view mask is empty")
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, columns.min(), columns.max() + 1
    box_w, box_h = float(x1 - x0), float(y1 - y0)
    aspect = width / height
    box_w, box_h = max(box_w, box_h * aspect), max(box_h, box_w / aspect)
    image_h, image_w = mask.shape
    crop_w, crop_h = min(int(np.ceil(box_w)), image_w), min(int(np.ceil(box_h)), image_h)
    left = int(np.clip(np.floor((x0 + x1 - crop_w) / 2), 0, image_w - crop_w))
    top = int(np.clip(np.floor((y0 + y1 - crop_h) / 2), 0, image_h - crop_h))
    return CropBox(left, top, crop_w, crop_h)


def network_grid(
    raw: Camera,
    undistorted: Camera,
    fov_mask: np.ndarray,
    height: int,
    width: int,
    network_K: np.ndarray | None = None,
) -> GridMapping:
    """The grid mapping of a video: ``raw`` (calibrated) camera, ``undistorted`` pinhole camera,
    the :func:`crop_box` of ``fov_mask: (H0, W0)`` bool and the network grid ``height x width``.

    ``network_K: (3, 3)``: the network camera's matrix where it is known (the sparse data's
    ``K``, cropped from the SfM camera); by default :func:`crop_intrinsics` of ``undistorted``.
    """
    box = crop_box(fov_mask, height, width)
    if network_K is None:
        network_K = crop_intrinsics(undistorted.K, box, height, width)
    return GridMapping(raw, undistorted, box, Camera.pinhole(network_K, width, height))


def resize_frame(image: np.ndarray, box: CropBox, height: int, width: int) -> np.ndarray:
    """Crop ``image: (H, W, 3)`` to ``box`` and resize (area averaging) to ``(height, width, 3)``."""
    crop = image[box.y0 : box.y0 + box.height, box.x0 : box.x0 + box.width]
    return cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA)


def resize_mask(mask: np.ndarray, box: CropBox, height: int, width: int) -> np.ndarray:
    """``mask: (H, W)`` bool at training resolution: pixels wholly inside the field of view."""
    crop = mask[box.y0 : box.y0 + box.height, box.x0 : box.x0 + box.width].astype(np.float32)
    return cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA) > 0.999


def soft_mask_weights(counts: np.ndarray, sigma: float | None = None) -> np.ndarray:
    """Sparse soft mask values (eq. 5) ``1 - exp(-n / sigma)`` of ``counts: (P,)`` frames per point.

    ``sigma`` defaults to the mean of ``counts`` (the paper: the mean track length).
    """
    counts = np.asarray(counts, dtype=np.float64)
    sigma = float(counts.mean()) if sigma is None else sigma
    if sigma <= 0:
        raise ValueError(f"sigma of the soft mask must be positive, got {sigma}")
    return 1.0 - np.exp(-counts / sigma)


def project_visible_points(
    xyz: np.ndarray,
    visibility: pd.DataFrame,
    cam_from_world: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
) -> pd.DataFrame:
    """Observations ``frame_pos, point, u, v, depth`` of the visible (frame, point) pairs.

    ``xyz: (P, 3)`` world points, ``visibility`` the table ``frame_pos, point_row, point``
    (``point_row`` indexes ``xyz``), ``cam_from_world: (N, 4, 4)``, ``K: (3, 3)`` and
    ``mask: (H, W)`` bool at the output resolution. Pairs are kept where the projection (eqs.
    1-2) rounds to a pixel inside the image and the mask and ``z > 0``.
    """
    frame_pos = visibility["frame_pos"].to_numpy(np.int64)
    rows = visibility["point_row"].to_numpy(np.int64)
    rotation, translation = cam_from_world[frame_pos, :3, :3], cam_from_world[frame_pos, :3, 3]
    points_cam = np.einsum("nij,nj->ni", rotation, xyz[rows]) + translation
    uv, z = project(points_cam, K)
    height, width = mask.shape
    with np.errstate(invalid="ignore"):
        pixel = np.rint(uv)
        keep = (z > 0) & np.all(np.isfinite(uv), axis=1)
        keep &= (pixel[:, 0] >= 0) & (pixel[:, 0] < width) & (pixel[:, 1] >= 0)
        keep &= pixel[:, 1] < height
    pixel = pixel[keep].astype(np.int64)
    inside = mask[pixel[:, 1], pixel[:, 0]]
    kept = np.flatnonzero(keep)[inside]
    return pd.DataFrame(
        {
            "frame_pos": frame_pos[kept],
            "point": visibility["point"].to_numpy(np.int64)[kept],
            "u": uv[kept, 0],
            "v": uv[kept, 1],
            "depth": z[kept],
        }
    )


def build_sparse_video(
    read_image: Callable[[int], np.ndarray],
    fov_mask: np.ndarray,
    K: np.ndarray,
    frame_index: np.ndarray,
    cam_from_world: np.ndarray,
    points: pd.DataFrame,
    visibility: pd.DataFrame,
    options: SparseDataOptions,
    divisor: int,
    segment: np.ndarray | None = None,
) -> SparseVideo:
    """The :class:`SparseVideo` of one video at the training resolution ``options.height x
    options.width``.

    Args:
        read_image: undistorted frame ``(H0, W0, 3)`` uint8 RGB of a registered frame position.
        fov_mask: ``(H0, W0)`` bool eroded field of view of the undistorted frames.
        K: ``(3, 3)`` pinhole intrinsics of the undistorted frames.
        frame_index: ``(N,)`` video frame index of each registered frame.
        cam_from_world: ``(N, 4, 4)`` world-to-camera poses.
        points: inlier points ``point, x, y, z, track_length``.
        visibility: smoothed visibility ``frame_pos, point`` (points not in ``points`` ignored).
        options: ``soft_mask``, ``"soft"`` (eq. 5) or ``"binary"`` (weight 1, the authors'
            final code); ``count``, ``n`` of eq. 5: ``"track"`` (frames SfM triangulated the
            point from) or ``"smoothed"`` (frames it is visible in after smoothing).
        divisor: ``options.height`` and ``options.width`` must be multiples of it (the
            network's, :func:`endodepth.learning.model.size_divisor`).
        segment: ``(N,)`` SfM segment of each registered frame (default: all 0).
    """
    height, width = options.height, options.width
    if height % divisor or width % divisor:
        raise ValueError(f"training resolution {height}x{width} must be a multiple of {divisor}")
    box = crop_box(fov_mask, height, width)
    mask = resize_mask(fov_mask, box, height, width)
    K_train = crop_intrinsics(K, box, height, width)
    images = np.stack(
        [resize_frame(read_image(j), box, height, width) for j in range(len(frame_index))]
    )
    row_of = pd.Series(np.arange(len(points)), index=points["point"].to_numpy())
    visible = visibility[visibility["point"].isin(row_of.index)]
    visible = visible.assign(point_row=row_of.loc[visible["point"].to_numpy()].to_numpy())
    xyz = points[["x", "y", "z"]].to_numpy(np.float64)
    observations = project_visible_points(xyz, visible, cam_from_world, K_train, mask)
    table = points[["point", "x", "y", "z", "track_length"]].reset_index(drop=True)
    if options.soft_mask == "binary":
        table["weight"] = 1.0
    elif options.soft_mask == "soft":
        if options.count == "track":
            counts = table["track_length"].to_numpy()
        elif options.count == "smoothed":
            per_point = visible.groupby("point").size()
            counts = per_point.reindex(table["point"], fill_value=0).to_numpy()
        else:
            raise ValueError(
                f"unknown soft-mask count {options.count!r}; use 'track' or 'smoothed'"
            )
        table["weight"] = soft_mask_weights(counts)
    else:
        raise ValueError(f"unknown soft mask {options.soft_mask!r}; use 'soft' or 'binary'")
    return SparseVideo(
        images=images,
        mask=mask,
        K=K_train,
        frame_index=np.asarray(frame_index, dtype=np.int64),
        cam_from_world=np.asarray(cam_from_world, dtype=np.float64),
        points=table,
        observations=observations,
        segment=segment,
    )


def sparse_statistics(video: SparseVideo, sfm_points: int) -> dict:
    """The figures the paper reports ("Experiment Setup"), for one video.

    ``sfm_points`` is the size of the SfM reconstruction before filtering. Valid pixels are the
    distinct pixels holding a point, as a percentage of the image and of the mask.
    """
    per_frame = (
        video.observations.groupby("frame_pos").size().reindex(range(len(video)), fill_value=0)
    )
    pixel = np.rint(video.observations["v"]).astype(np.int64) * video.width + np.rint(
        video.observations["u"]
    ).astype(np.int64)
    distinct = (
        pd.DataFrame({"frame_pos": video.observations["frame_pos"], "pixel": pixel})
        .drop_duplicates()
        .groupby("frame_pos")
        .size()
        .reindex(range(len(video)), fill_value=0)
    )
    valid_percent = 100.0 * distinct.to_numpy() / (video.height * video.width)
    return {
        "registered_frames": len(video),
        "segments": video.segment_count,
        "sfm_points": sfm_points,
        "points": len(video.points),
        "projected_points_per_image_mean": float(per_frame.mean()),
        "projected_points_per_image_std": float(per_frame.std(ddof=0)),
        "valid_pixels_percent_mean": float(valid_percent.mean()),
        "valid_pixels_percent_std": float(valid_percent.std(ddof=0)),
        "valid_mask_pixels_percent_mean": float(
            (100.0 * distinct.to_numpy() / max(int(video.mask.sum()), 1)).mean()
        ),
        "mean_weight": float(video.points["weight"].mean()) if len(video.points) else 0.0,
        "height": video.height,
        "width": video.width,
    }
