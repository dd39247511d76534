"""SfM of a folder of undistorted frames measured against a reference SfM (the authors').

The reference is the layout of the authors' example training data
(github.com/lppllppl920/EndoscopyDepthEstimation-Pytorch, ``example_training_data_root``), as in
``../shared/data/real_sinus_dev/`` (its SOURCE.txt):

- ``camera_intrinsics_per_view``: ``fx, fy, cx, cy``, one number a line (pixels, pinhole);
- ``undistorted_mask.bmp``: field-of-view mask (> 127 inside);
- ``motion.yaml``: one camera-to-world pose per registered frame, ``poses[]: poses[i]:
  position: {x, y, z}, orientation: {x, y, z, w}``, in the reference's arbitrary scale;
- ``visible_view_indexes``: the frame number of each pose, one a line;
- frames ``<frame number, 8 digits>.jpg``.

This module reads that layout (here only) and measures :func:`endodepth.training_data.sfm.
reconstruct` on it: models, registered frames, camera path error after a similarity fit,
points after the project's point filter, wall time.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from endodepth.geometry import invert, umeyama
from endodepth.training_data.point_filter import PointFilterOptions, filter_points
from endodepth.training_data.sfm import SfmOptions, read_model, reconstruct_frames

__all__ = ["ReferenceSfm", "measure_sfm", "path_error_percent", "read_reference", "resize_frames"]


@dataclass(frozen=True)
class ReferenceSfm:
    """A reference folder: frames, camera, mask and the reference camera path.

    Attributes:
        folder: the folder.
        image_names: frame file names, sorted.
        K: ``(3, 3)`` pinhole matrix of the frames (OpenCV pixels).
        mask_path: the field-of-view mask.
        frame_index: ``(M,)`` int64 frame numbers of the reference poses.
        centres: ``(M, 3)`` float64 reference camera centres (world frame).
    """

    folder: Path
    image_names: list[str]
    K: np.ndarray
    mask_path: Path
    frame_index: np.ndarray
    centres: np.ndarray


def read_reference(folder: str | Path) -> ReferenceSfm:
    """Read the authors' layout in ``folder`` (module docstring)."""
    folder = Path(folder)
    fx, fy, cx, cy = np.loadtxt(folder / "camera_intrinsics_per_view", dtype=np.float64)[:4]
    poses = yaml.safe_load((folder / "motion.yaml").read_text())["poses[]"]
    centres = np.array(
        [[poses[f"poses[{i}]"]["position"][axis] for axis in "xyz"] for i in range(len(poses))]
    )
    frame_index = np.loadtxt(folder / "visible_view_indexes", dtype=np.int64).reshape(-1)
    if len(frame_index) != len(centres):
        raise ValueError(
            f"{folder}: {len(centres)} poses in motion.yaml but {len(frame_index)} frame numbers "
            "in visible_view_indexes"
        )
    return ReferenceSfm(
        folder=folder,
        image_names=sorted(p.name for p in folder.glob("*.jpg") if p.stem.isdigit()),
        K=np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
        mask_path=folder / "undistorted_mask.bmp",
        frame_index=frame_index,
        centres=centres,
    )


def path_error_percent(centres: np.ndarray, reference_centres: np.ndarray) -> float:
    """Camera-centre RMSE after a similarity (Umeyama) fit of ``centres: (N, 3)`` to
    ``reference_centres: (N, 3)``, in % of the reference path length."""
    scale, rotation, translation = umeyama(centres, reference_centres)
    error = np.linalg.norm(scale * centres @ rotation.T + translation - reference_centres, axis=1)
    path = np.linalg.norm(np.diff(reference_centres, axis=0), axis=1).sum()
    return float(100 * np.sqrt(np.mean(error**2)) / path)


def resize_frames(reference: ReferenceSfm, width: int, output: Path) -> ReferenceSfm:
    """The reference with its frames and mask resized to ``width`` (aspect kept) in ``output``.

    Pixel-centre rule: ``u' = (u + 0.5) s - 0.5`` with ``s = width / W``, so ``fx' = s fx`` and
    ``cx' = (cx + 0.5) s - 0.5`` (and so for y with ``s_y = height' / H``).
    """
    output.mkdir(parents=True, exist_ok=True)
    image = cv2.imread(str(reference.folder / reference.image_names[0]))
    height = round(image.shape[0] * width / image.shape[1])
    scale = np.array([width / image.shape[1], height / image.shape[0]])
    for name in reference.image_names:
        image = cv2.imread(str(reference.folder / name))
        small = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        if not cv2.imwrite(str(output / name), small, [cv2.IMWRITE_JPEG_QUALITY, 100]):
            raise OSError(f"could not write {output / name}")
    mask = cv2.imread(str(reference.mask_path), cv2.IMREAD_GRAYSCALE)
    mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_AREA)
    mask_path = output / "fov_mask.png"
    if not cv2.imwrite(str(mask_path), np.where(mask > 127, 255, 0).astype(np.uint8)):
        raise OSError(f"could not write {mask_path}")
    K = reference.K.copy()
    K[:2, :2] *= scale[:, None]
    K[:2, 2] = (K[:2, 2] + 0.5) * scale - 0.5
    return ReferenceSfm(
        folder=output,
        image_names=reference.image_names,
        K=K,
        mask_path=mask_path,
        frame_index=reference.frame_index,
        centres=reference.centres,
    )


def measure_sfm(
    reference: ReferenceSfm,
    options: SfmOptions | None = None,
    threads: int = 2,
    point_filter: PointFilterOptions | None = None,
) -> dict:
    """Reconstruct the reference's frames and compare with the reference.

    ``options`` and ``point_filter`` default to the stages' defaults.

    Returns ``frames, models, registered`` (by the chosen model), ``segments, segment_frames``
    (the SfM segments kept and their frames), ``path_error_percent`` (of the chosen model's
    frames that the reference also has), ``points, filtered_points`` (inliers of the point
    filter, all segments), the inliers of each of its two default filters,
    ``mean_track_length, mean_reprojection_error_px, problems, sfm_s`` (wall seconds) and
    where they went: ``extraction_s, matching_s, mapping_s`` (all attempts).
    """
    with tempfile.TemporaryDirectory(prefix="sfm-reference-") as work:
        start = time.perf_counter()
        quality = reconstruct_frames(
            reference.folder,
            reference.image_names,
            reference.mask_path,
            reference.K,
            Path(work) / "sfm",
            options or SfmOptions(),
            threads=threads,
            source=str(reference.folder),
        )
        seconds = time.perf_counter() - start
        model = read_model(Path(work) / "sfm")
    chosen = quality[quality["chosen"]].iloc[0]
    first = model.segment == 0
    common, at_model, at_reference = np.intersect1d(
        model.frame_index[first], reference.frame_index, return_indices=True
    )
    centres = invert(model.cam_from_world[first][at_model])[:, :3, 3]
    points = filter_points(model, point_filter or PointFilterOptions())
    return {
        "frames": len(reference.image_names),
        "models": int(chosen["models"]),
        "registered": int(first.sum()),
        "segments": int(model.segment.max()) + 1,
        "segment_frames": len(model.frame_index),
        "compared_frames": len(common),
        "path_error_percent": path_error_percent(centres, reference.centres[at_reference]),
        "points": len(points),
        "filtered_points": int(points["inlier"].sum()),
        "statistical_inliers": int(points["inlier_statistical"].sum()),
        "triangulation_angle_inliers": int(points["inlier_triangulation_angle"].sum()),
        "mean_track_length": float(chosen["mean_track_length"]),
        "mean_reprojection_error_px": float(chosen["mean_reprojection_error_px"]),
        "problems": chosen["problems"],
        "attempts": int(quality["attempt"].nunique()),
        "sfm_s": seconds,
        "extraction_s": float(chosen["extraction_s"]),
        "matching_s": float(chosen["matching_s"]),
        "mapping_s": float(quality.groupby("attempt")["mapping_s"].first().sum()),
        "dropped_frames": int(chosen["dropped_frames"]),
    }
