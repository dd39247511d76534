"""Depth for any video, no SfM needed: the paper's application phase.

A trained network predicts depth from one undistorted frame. It was trained on frames cropped to
the field of view and resized to a fixed network grid (the ``sparse_data`` stage), so a frame of
any camera is brought to that grid by the same rule (:func:`network_view`): the crop box around
the field-of-view mask with the network's aspect ratio (``sparse_data.crop_box``), resized to
``height x width`` (``sparse_data.resize_frame``), the intrinsics adjusted
(``grid.crop_intrinsics``). The predicted depth is resized back to the crop box (bilinear,
OpenCV pixel centres, the inverse of the grid mapping's resize) and placed on the **undistorted
grid** of the input camera, NaN outside the crop box and the field of view; it back-projects with
the input camera's ``K`` (:func:`endodepth.geometry.backproject`). A camera of another resolution
than the training frames therefore works, and a frame and its resized copy back-project to the
same 3D points (tests/test_inference.py).

Scale: the network's depth is defined up to a global scale (paper, "Monocular Depth
Estimation"): the output is in **network units** (``Z'``), not in mm. Where SfM points of the
frame are known, ``median(z_sfm) / median(Z')`` over them puts it in SfM units
(bench/sim_to_real.py does so).

The ``infer`` rule writes one folder per (model, video) with :func:`write_inference`; the layout
is documented in docs/data-formats.md ("Inference folder").
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
import torch

from endodepth.atomic import atomic_path
from endodepth.camera import Camera, fov_mask, write_camera
from endodepth.geometry import backproject
from endodepth.grid import GridMapping
from endodepth.learning.model import FCDenseNet, to_network_input
from endodepth.options import StageOptions
from endodepth.training_data.sparse_data import (
    SparseDataOptions,
    network_grid,
    resize_frame,
    resize_mask,
)
from endodepth.training_data.undistortion import UndistortedFolder, frame_from_name
from endodepth.video import write_video

__all__ = [
    "DEPTH_PNG_MAX",
    "InferenceOptions",
    "NetworkView",
    "depth_colour",
    "depth_png",
    "network_view",
    "predict_depth",
    "predict_depths",
    "preview_frame",
    "write_inference",
    "write_point_cloud",
]

log = logging.getLogger(__name__)

DEPTH_PNG_MAX = 65535


@dataclass(frozen=True)
class InferenceOptions(StageOptions):
    """Options of the ``infer`` rule (config section ``inference``, see the schema).

    ``height, width``: the network grid; ``None`` takes the training resolution
    (:meth:`grid`)."""

    section: ClassVar[str] = "inference"

    batch_size: int = 8
    height: int | None = None
    width: int | None = None
    point_clouds: bool = False
    preview_height: int = 256
    preview_fps: float = 10.0

    def grid(self, training: SparseDataOptions) -> tuple[int, int]:
        """Network grid ``(height, width)``: these options', else the training resolution's."""
        return self.height or training.height, self.width or training.width


@dataclass(frozen=True)
class NetworkView:
    """One camera seen through the network grid (the resolution rule of the module docstring).

    Attributes:
        camera: the undistorted pinhole camera of the input frames (``H x W``).
        fov: ``(H, W)`` bool field of view of the input frames.
        grid: the crop box and network size (``raw`` and ``undistorted`` are both ``camera``).
        K: ``(3, 3)`` intrinsics of the network grid.
        mask: ``(height, width)`` bool, network pixels wholly inside the field of view.
    """

    camera: Camera
    fov: np.ndarray
    grid: GridMapping
    K: np.ndarray
    mask: np.ndarray

    def network_image(self, image: np.ndarray) -> np.ndarray:
        """Frame ``(H, W, 3)`` uint8 RGB of the camera -> ``(height, width, 3)`` network input."""
        if image.shape != (self.camera.height, self.camera.width, 3) or image.dtype != np.uint8:
            raise ValueError(
                f"image {image.shape} {image.dtype} does not match the camera: expected "
                f"({self.camera.height}, {self.camera.width}, 3) uint8 RGB"
            )
        return resize_frame(image, self.grid.crop, self.grid.height, self.grid.width)

    def undistorted_depth(self, depth: np.ndarray) -> np.ndarray:
        """Network-grid depth ``(height, width)`` -> ``(H, W)`` float32 on the camera's grid,
        bilinear inside the crop box, NaN outside it and outside the field of view."""
        box = self.grid.crop
        inside = cv2.resize(
            np.ascontiguousarray(depth, dtype=np.float32),
            (box.width, box.height),
            interpolation=cv2.INTER_LINEAR,
        )
        full = np.full((self.camera.height, self.camera.width), np.nan, dtype=np.float32)
        full[box.y0 : box.y0 + box.height, box.x0 : box.x0 + box.width] = inside
        full[~self.fov] = np.nan
        return full


def network_view(
    camera: Camera,
    mask: np.ndarray | None = None,
    height: int = SparseDataOptions.height,
    width: int = SparseDataOptions.width,
) -> NetworkView:
    """The :class:`NetworkView` of an undistorted pinhole ``camera`` for a ``height x width``
    network grid (the training resolution, ``sparse_data.height x width``).

    ``mask: (H, W)`` bool is the field of view; ``None`` takes the camera's circular field of
    view, or the whole image where the camera has none.
    """
    if any(camera.distortion):
        raise ValueError(
            f"the camera has lens distortion {list(camera.distortion)}; depth is predicted on "
            "undistorted frames: undistort them first (the undistort stage) and pass its camera"
        )
    if mask is None:
        mask = fov_mask(camera)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (camera.height, camera.width):
        raise ValueError(
            f"field-of-view mask {mask.shape} does not match the camera "
            f"({camera.height}, {camera.width})"
        )
    grid = network_grid(camera, camera, mask, height, width)
    K = grid.network_K
    return NetworkView(camera, mask, grid, K, resize_mask(mask, grid.crop, height, width))


@torch.inference_mode()
def predict_depths(
    model: FCDenseNet, images: np.ndarray, batch_size: int = 8, device: str = "cpu"
) -> np.ndarray:
    """Depth up to scale ``(N, H, W)`` float32 of network-grid frames ``images: (N, H, W, 3)``
    uint8 RGB; the log gets the progress and the rate."""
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


def predict_depth(
    model: FCDenseNet,
    image: np.ndarray,
    camera: Camera,
    mask: np.ndarray | None = None,
    *,
    height: int = SparseDataOptions.height,
    width: int = SparseDataOptions.width,
    device: str = "cpu",
) -> tuple[np.ndarray, Camera]:
    """Depth of one undistorted frame ``image: (H, W, 3)`` uint8 RGB of ``camera``.

    The frame is brought to the ``height x width`` network grid the model was trained at by the
    resolution rule (:func:`network_view`, ``mask`` as there). Returns the depth ``(H, W)``
    float32 in network units (up to scale) on the camera's own undistorted grid, NaN outside the
    crop box and the field of view, and the camera it belongs to (``camera`` itself).
    """
    view = network_view(camera, mask, height, width)
    depth = predict_depths(model, view.network_image(image)[None], 1, device)[0]
    return view.undistorted_depth(depth), camera


def depth_png(depth: np.ndarray) -> tuple[np.ndarray, float]:
    """16-bit PNG form ``(H, W)`` uint16 of ``depth: (H, W)`` (NaN where unknown) and its scale:
    ``depth = png * scale`` where ``png > 0``; 0 means no depth; the largest depth is 65535."""
    valid = np.isfinite(depth) & (depth > 0)
    top = float(depth[valid].max()) if valid.any() else 1.0
    scale = top / DEPTH_PNG_MAX
    png = np.zeros(depth.shape, dtype=np.uint16)
    png[valid] = np.clip(np.rint(depth[valid] / scale), 1, DEPTH_PNG_MAX).astype(np.uint16)
    return png, scale


def depth_colour(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """RGB ``(H, W, 3)`` uint8 picture of ``depth`` (turbo from ``near`` to ``far``, black where
    NaN)."""
    valid = np.isfinite(depth)
    scaled = np.zeros(depth.shape, dtype=np.uint8)
    span = max(far - near, 1e-12)
    scaled[valid] = np.clip((depth[valid] - near) / span * 255.0, 0, 255).astype(np.uint8)
    colour = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    colour[~valid] = 0
    return colour


def preview_frame(
    image: np.ndarray, depth: np.ndarray, view: NetworkView, near: float, far: float, height: int
) -> np.ndarray:
    """Frame beside its colour-mapped depth (``near`` to ``far``), both cropped to the crop box
    and resized to ``height`` rows: ``(height, 2 w, 3)`` uint8 RGB with ``w`` even."""
    box = view.grid.crop
    size = (2 * max(1, round(height * box.width / box.height / 2)), height)
    rows, columns = slice(box.y0, box.y0 + box.height), slice(box.x0, box.x0 + box.width)
    frame = cv2.resize(image[rows, columns], size, interpolation=cv2.INTER_AREA)
    colour = depth_colour(depth[rows, columns], near, far)
    return np.hstack([frame, cv2.resize(colour, size, interpolation=cv2.INTER_NEAREST)])


def write_point_cloud(
    path: str | Path, depth: np.ndarray, image: np.ndarray, mask: np.ndarray, K: np.ndarray
) -> None:
    """Coloured PLY of ``depth: (H, W)`` inside ``mask`` (and where finite, > 0), camera frame."""
    valid = mask & np.isfinite(depth) & (depth > 0)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(backproject(np.nan_to_num(depth), K)[valid])
    cloud.colors = o3d.utility.Vector3dVector(image[valid].astype(np.float64) / 255.0)
    if not o3d.io.write_point_cloud(str(path), cloud):
        raise OSError(f"could not write point cloud {path}")


def _write_image(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"OpenCV could not write {path}; is the disk full or the folder writable?")


def _network_input(undistorted: UndistortedFolder, name: str, view: NetworkView) -> np.ndarray:
    """Network-grid frame of the undistorted image ``name``; ``ValueError`` naming the file."""
    image = undistorted.read_image(name)  # a damaged file is named there
    try:
        return view.network_image(image)
    except (ValueError, cv2.error) as error:
        raise ValueError(
            f"{undistorted.images / name}: {error}; every frame of the folder must be a "
            f"{view.camera.width}x{view.camera.height} RGB image (camera.json): rerun undistort"
        ) from error


def _write_frames(
    out: Path,
    undistorted: UndistortedFolder,
    names: list[str],
    depths: np.ndarray,
    view: NetworkView,
    depth_range: tuple[float, float],
    options: InferenceOptions,
    rows: list[dict],
) -> Iterator[np.ndarray]:
    """Write each frame's depth files into ``out`` (a row of ``frames.tsv`` into ``rows``) and
    yield its preview frame, so that the preview is encoded as the frames are written."""
    camera, start = view.camera, time.perf_counter()
    for count, (name, network_depth) in enumerate(zip(names, depths, strict=True)):
        frame, image = frame_from_name(name), undistorted.read_image(name)
        depth = view.undistorted_depth(network_depth)
        stem = f"{frame:06d}"
        np.savez_compressed(out / "depth" / f"{stem}.npz", depth=depth, K=camera.K)
        png, scale = depth_png(depth)
        _write_image(out / "depth_png" / f"{stem}.png", png)
        if options.point_clouds:
            write_point_cloud(out / "points" / f"{stem}.ply", depth, image, view.fov, camera.K)
        valid = depth[np.isfinite(depth)]
        rows.append(
            {"frame": frame, "depth_png_scale": scale, "depth_median": float(np.median(valid))}
        )
        yield preview_frame(image, depth, view, *depth_range, options.preview_height)
        if (count + 1) % 50 == 0 or count + 1 == len(names):
            rate = (count + 1) / (time.perf_counter() - start)
            log.info("wrote %d/%d frames (%.1f frames/s)", count + 1, len(names), rate)


def write_inference(
    folder: str | Path,
    undistorted: UndistortedFolder,
    model: FCDenseNet,
    training: SparseDataOptions,
    options: InferenceOptions,
    device: str = "cpu",
) -> int:
    """Predict every frame of an ``undistort`` folder and write the inference folder (layout in
    docs/data-formats.md) under a temporary name, renamed to ``folder`` when complete. The
    network grid is ``options.grid(training)``. Returns the number of frames."""
    camera, names = undistorted.camera(), undistorted.image_names()
    height, width = options.grid(training)
    view = network_view(camera, undistorted.mask(), height, width)
    crop = view.grid.crop
    log.info(
        "%d frames %dx%d, crop box %s, network grid %dx%d",
        len(names), camera.width, camera.height, crop, width, height,
    )  # fmt: skip
    inputs = np.stack([_network_input(undistorted, name, view) for name in names])
    depths = predict_depths(model, inputs, options.batch_size, device)
    near, far = (float(q) for q in np.percentile(depths[:, view.mask], [1, 99]))
    rows: list[dict] = []
    with atomic_path(folder) as out:
        if out.exists():  # left by a job that was killed
            shutil.rmtree(out)
        for sub in ["depth", "depth_png"] + ["points"] * options.point_clouds:
            (out / sub).mkdir(parents=True)
        write_camera(out / "camera.json", camera)
        frames = _write_frames(out, undistorted, names, depths, view, (near, far), options, rows)
        write_video(out / "preview.mp4", frames, options.preview_fps)
        pd.DataFrame(rows).to_csv(out / "frames.tsv", sep="\t", index=False)
        summary = {
            "depth_unit": "network units (depth up to a global scale)",
            "network": {"height": height, "width": width},
            "crop": {"x0": crop.x0, "y0": crop.y0, "width": crop.width, "height": crop.height},
            "preview_depth_range": [near, far],
            "frames": len(names),
        }
        (out / "inference.json").write_text(json.dumps(summary, indent=2) + "\n")
    return len(names)
