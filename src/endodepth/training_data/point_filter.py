"""Removal of extreme outliers from the sparse SfM cloud (paper, "Data Preprocessing").

Three filters, each giving a per-point inlier flag, combined by logical AND:

- ``statistical`` (default): Open3D's statistical outlier removal, a point is an outlier when its
  mean distance to its ``neighbours`` nearest points exceeds the cloud's mean of that distance by
  more than ``std_ratio`` standard deviations (per SfM segment: each has its own world frame).
- ``photometric`` (the authors' released code): with a light at the camera, the brightness of a
  surface point falls with the square of its depth, so ``a = z^2 V`` (``V``: HSV value of the
  bilateral-filtered frame at the point) is roughly constant within a frame. Per frame the
  window of ``a`` around its histogram mode holding ``keep_fraction`` of the frame's points
  marks the others as flagged; a point is an outlier when flagged in at least half of the
  frames that see it.
- ``triangulation_angle`` (default, not in the paper): a point is an outlier when its
  *parallax*, the largest angle between the viewing rays of the frames that observe it times the
  focal length in pixels (``f * angle``, about the largest image displacement its views give),
  is below ``min_triangulation_parallax_px``. The depth of a point seen under a small angle is
  poorly constrained: its relative depth error is about the keypoint noise over the parallax
  (noise in pixels over ``f`` is the noise in radians), so one pixel limit means one depth
  precision at any image resolution, where one angle would not (14 px is 5.3 degrees on the
  152-px undistorted synthetic camera, 1.2 degrees on the 677-px real sinus frames). With
  forward camera motion these points carry most of the error of the sparse flow to distant
  frames (docs/training-data.md).

Points are never dropped here: the table keeps every point with its flags.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np
import open3d as o3d
import pandas as pd

from endodepth.geometry import invert, transform
from endodepth.options import StageOptions
from endodepth.training_data.sfm import SfmModel

__all__ = [
    "FILTERS",
    "PointFilterOptions",
    "filter_points",
    "mode_window",
    "photometric_inliers",
    "statistical_inliers",
    "triangulation_angles",
]

FILTERS = ("statistical", "photometric", "triangulation_angle")


@dataclass(frozen=True)
class PointFilterOptions(StageOptions):
    """Options of :func:`filter_points` (config section ``filter_points``, see the schema)."""

    section: ClassVar[str] = "filter_points"

    methods: tuple[str, ...] = ("statistical", "triangulation_angle")
    neighbours: int = 20
    std_ratio: float = 2.0
    keep_fraction: float = 0.99
    min_triangulation_parallax_px: float = 14.0


def statistical_inliers(xyz: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """Inlier flags ``(N,)`` bool of ``xyz: (N, 3)`` by Open3D's statistical outlier removal."""
    if len(xyz) <= neighbours:
        return np.ones(len(xyz), dtype=bool)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, np.float64)))
    _, kept = cloud.remove_statistical_outlier(nb_neighbors=neighbours, std_ratio=std_ratio)
    inliers = np.zeros(len(xyz), dtype=bool)
    inliers[np.asarray(kept, dtype=np.int64)] = True
    return inliers


def mode_window(values: np.ndarray, keep_fraction: float, bins: int = 100) -> np.ndarray:
    """Flags ``(N,)`` bool of ``values: (N,)`` inside the histogram window grown around the mode.

    Starting at the fullest bin, the window takes the fuller of its two neighbouring bins until it
    holds at least ``keep_fraction`` of the values.
    """
    if len(values) == 0:
        return np.zeros(0, dtype=bool)
    counts, edges = np.histogram(values, bins=bins)
    low = high = int(np.argmax(counts))
    held, needed = counts[low], keep_fraction * len(values)
    while held < needed:
        left = counts[low - 1] if low > 0 else -1
        right = counts[high + 1] if high < bins - 1 else -1
        if left >= right:
            low -= 1
            held += left
        else:
            high += 1
            held += right
    return (values >= edges[low]) & (values <= edges[high + 1])


def _row_of_point(model: SfmModel) -> pd.Series:
    """Row in ``model.points`` of each point id."""
    return pd.Series(np.arange(len(model.points)), index=model.points["point"].to_numpy())


def photometric_inliers(
    model: SfmModel,
    read_image: Callable[[str], np.ndarray],
    keep_fraction: float,
    bins: int = 100,
) -> np.ndarray:
    """Inlier flags ``(P,)`` bool of ``model.points`` by the inverse-square photometric test.

    ``read_image(name)`` returns the undistorted frame ``(H, W, 3)`` uint8 RGB of an image name.
    """
    xyz = model.points[["x", "y", "z"]].to_numpy(np.float64)
    row = _row_of_point(model)
    flagged = np.zeros(len(xyz), dtype=np.int64)
    seen = np.zeros(len(xyz), dtype=np.int64)
    for frame_pos, observed in model.observations.groupby("frame_pos"):
        image = read_image(model.image_names[frame_pos])
        value = cv2.cvtColor(cv2.bilateralFilter(image, 5, 50, 5), cv2.COLOR_RGB2HSV)[..., 2]
        rows = row.loc[observed["point"].to_numpy()].to_numpy()
        depth = transform(model.cam_from_world[frame_pos], xyz[rows])[:, 2]
        u = np.clip(np.rint(observed["u"].to_numpy()).astype(int), 0, model.width - 1)
        v = np.clip(np.rint(observed["v"].to_numpy()).astype(int), 0, model.height - 1)
        brightness = depth**2 * value[v, u].astype(np.float64)
        flagged[rows] += ~mode_window(brightness, keep_fraction, bins)
        seen[rows] += 1
    return flagged * 2 < np.maximum(seen, 1)


def triangulation_angles(model: SfmModel) -> np.ndarray:
    """Largest angle (degrees) between two viewing rays of each point, ``(P,)`` in the order of
    ``model.points``; 0 for a point observed in fewer than two frames."""
    xyz = model.points[["x", "y", "z"]].to_numpy(np.float64)
    rows = _row_of_point(model).loc[model.observations["point"].to_numpy()].to_numpy()
    centres = invert(model.cam_from_world)[:, :3, 3]
    rays = xyz[rows] - centres[model.observations["frame_pos"].to_numpy()]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    order = np.argsort(rows, kind="stable")
    bounds = np.searchsorted(rows[order], np.arange(len(xyz) + 1))
    angles = np.zeros(len(xyz))
    for point, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        track = rays[order[start:stop]]
        if len(track) > 1:
            angles[point] = np.degrees(np.arccos(np.clip((track @ track.T).min(), -1.0, 1.0)))
    return angles


def filter_points(
    model: SfmModel,
    options: PointFilterOptions,
    read_image: Callable[[str], np.ndarray] | None = None,
) -> pd.DataFrame:
    """The points table of ``model`` with one inlier flag per filter and their AND ``inlier``.

    Columns: ``point, x, y, z, track_length, error_px, segment, triangulation_angle_deg,
    triangulation_parallax_px, inlier_statistical, inlier_photometric,
    inlier_triangulation_angle, inlier``; a filter not in ``options.methods`` flags every point
    as an inlier. ``read_image`` (undistorted frame of
    an image name) is needed by the photometric filter only.
    """
    methods = options.methods
    unknown = sorted(set(methods) - set(FILTERS))
    if unknown:
        raise ValueError(f"unknown point filters {unknown}; use some of {list(FILTERS)}")
    points = model.points.copy()
    xyz = points[["x", "y", "z"]].to_numpy(np.float64)
    points["triangulation_angle_deg"] = triangulation_angles(model)
    points["triangulation_parallax_px"] = model.K[0, 0] * np.radians(
        points["triangulation_angle_deg"].to_numpy()
    )
    every = np.ones(len(points), dtype=bool)
    points["inlier_statistical"] = every.copy()
    if "statistical" in methods:
        for _, rows in points.groupby("segment").indices.items():
            points.loc[points.index[rows], "inlier_statistical"] = statistical_inliers(
                xyz[rows], options.neighbours, options.std_ratio
            )
    if "photometric" in methods:
        if read_image is None:
            raise ValueError("the photometric filter needs the undistorted frames (read_image)")
        points["inlier_photometric"] = photometric_inliers(model, read_image, options.keep_fraction)
    else:
        points["inlier_photometric"] = every
    points["inlier_triangulation_angle"] = (
        points["triangulation_parallax_px"].to_numpy() >= options.min_triangulation_parallax_px
        if "triangulation_angle" in methods
        else every
    )
    points["inlier"] = points[[f"inlier_{name}" for name in FILTERS]].all(axis=1)
    return points
