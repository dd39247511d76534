"""CT-based evaluation (paper, "Experiment Setup" and Fig. 4): register a depth map to the CT surface.

One frame: depth prediction + intrinsics -> oriented point cloud (camera frame) -> ``n_points``
uniformly sampled points -> initial similarity from landmark pairs (Umeyama, robust to one bad
landmark) -> bounded IMLOP -> residual error, the mean distance of the registered points to
their closest surface points (mm). On synthetic data the true target registration error is reported as well. Formats and
conventions: docs/evaluation.md.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd
import trimesh
from scipy import ndimage

from endodepth.atomic import atomic_path
from endodepth.evaluation.imlop import ImlopOptions, ImlopResult, Similarity, Surface, register
from endodepth.geometry import backproject, rotation_angle_deg, transform, umeyama
from endodepth.options import StageOptions

__all__ = [
    "CtFrameResult",
    "CtOptions",
    "LANDMARK_COLUMNS",
    "LandmarkAlignment",
    "SURFACE_EXTENT_MM",
    "check_ct_units",
    "evaluate_frame",
    "frame_summary",
    "landmark_points",
    "orient_surface",
    "oriented_cloud",
    "read_first_registered_cloud",
    "read_landmarks",
    "read_surface",
    "residual_mm",
    "robust_initial_alignment",
    "sample_uniform",
    "target_registration_error",
    "true_points",
    "write_registered_clouds",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CtOptions(StageOptions):
    """The point sampling of the CT-based evaluation (config section ``evaluation.ct``, see the
    schema): ``n_points`` per frame, frame ``f`` of a video drawn with seed ``seed + f``; the
    units check of :func:`check_ct_units` (``landmark_tolerance_mm``); whether the initial
    alignment may leave one landmark out (:func:`robust_initial_alignment`)."""

    section: ClassVar[str] = "evaluation.ct"

    n_points: int = 3000
    seed: int = 0
    landmark_tolerance_mm: float = 5.0
    landmark_leave_one_out: bool = True


@dataclass(frozen=True)
class LandmarkAlignment:
    """The initial alignment of one frame and the landmark it left out."""

    similarity: Similarity
    left_out: int | None
    """Position of the landmark left out (None: all were used)."""
    median_distance_mm: float
    """Median distance of the placed cloud to the surface."""
    median_distance_all_mm: float
    """The same for the fit to every landmark."""


@dataclass(frozen=True)
class CtFrameResult:
    """Registration of one frame to the CT surface."""

    residual_mm: float
    """Mean distance of the registered points to their closest surface points."""
    tre_mm: float | None
    """Mean distance of the registered points to their true places (synthetic data only)."""
    initial_residual_mm: float
    initial_tre_mm: float | None
    """The same distance after the landmark alignment, before IMLOP (synthetic data only)."""
    registration: ImlopResult
    alignment: LandmarkAlignment
    """The initial alignment from the landmarks."""
    pixels: np.ndarray
    """``(N, 2)`` (u, v) of the sampled points."""
    points_cam: np.ndarray
    """``(N, 3)`` sampled points in the camera frame (units of the depth map)."""
    registered: np.ndarray
    """``(N, 3)`` sampled points after registration, in CT coordinates (mm)."""
    surface_flipped: bool
    """Whether the surface winding was reversed so that its normals face the cavity."""


def read_surface(path: str | os.PathLike, threads: int = 1) -> Surface:
    """CT surface mesh (PLY or any format trimesh reads, mm) as a :class:`Surface`.

    The winding is kept as stored (no processing), so face normals keep their side.
    """
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot read the CT surface mesh ({error})") from error
    if len(mesh.faces) == 0:
        raise ValueError(f"{path}: the CT surface has no triangles; export it as a triangle mesh")
    return Surface(mesh.vertices, mesh.faces, threads)


LANDMARK_COLUMNS = ["frame", "landmark", "u", "v", "x_mm", "y_mm", "z_mm"]
"""Columns of a landmarks CSV (docs/evaluation.md): raw-frame pixels (u, v), CT points in mm."""

MIN_FRAME_LANDMARKS = 3
"""Landmarks a frame needs: the similarity fit to the CT needs 3 points."""

SURFACE_EXTENT_MM = (5.0, 1000.0)
"""Plausible bounding-box diagonal of a CT surface in millimetres (the units rule)."""


def read_landmarks(path: str | os.PathLike) -> pd.DataFrame:
    """The landmarks CSV at ``path`` with :data:`LANDMARK_COLUMNS`, checked row by row.

    ``frame`` and ``landmark`` are integers >= 0, ``u, v, x_mm, y_mm, z_mm`` finite numbers and
    every frame has at least 3 landmarks (the similarity fit needs them). A bad value raises
    ``ValueError`` naming the file, the line (the header is line 1) and the column.
    """
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: cannot read the landmarks CSV ({error})") from error
    missing = [c for c in LANDMARK_COLUMNS if c not in raw.columns]
    if missing:
        raise ValueError(
            f"{path}: the landmarks CSV lacks the column(s) {missing}; it needs the header "
            f"{','.join(LANDMARK_COLUMNS)}"
        )
    if raw.empty:
        raise ValueError(f"{path}: the landmarks CSV has no rows")
    table = pd.DataFrame(
        {column: _landmark_column(path, raw[column], column) for column in LANDMARK_COLUMNS}
    )
    counts = table.groupby("frame").size()
    few = counts[counts < MIN_FRAME_LANDMARKS]
    if len(few):
        raise ValueError(
            f"{path}: frames {few.index.tolist()} have fewer than {MIN_FRAME_LANDMARKS} "
            f"landmarks; the similarity to the CT needs at least {MIN_FRAME_LANDMARKS} per frame"
        )
    return table


def _landmark_column(path: str | os.PathLike, values: pd.Series, column: str) -> np.ndarray:
    """One column of a landmarks CSV as numbers; raise naming the first bad row."""
    integer = column in ("frame", "landmark")
    numbers = pd.to_numeric(values, errors="coerce").to_numpy(np.float64)
    bad = ~np.isfinite(numbers)
    if integer:
        bad |= (numbers < 0) | (numbers != np.round(numbers))
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        kind = "an integer >= 0" if integer else "a finite number"
        raise ValueError(
            f"{path}: line {row + 2} (data row {row + 1}), column {column}: {values.iloc[row]!r} "
            f"is not {kind}; fix the row or remove it"
        )
    return numbers.astype(np.int64) if integer else numbers


def check_ct_units(
    surface: Surface,
    ct_points: np.ndarray,
    surface_path: str | os.PathLike,
    landmarks_path: str | os.PathLike,
    tolerance_mm: float,
) -> None:
    """The units rule: CT surface and landmarks in millimetres, landmarks on the surface.

    Raises ``ValueError`` naming the files when the surface's bounding-box diagonal is outside
    :data:`SURFACE_EXTENT_MM` (a mesh in metres or micrometres) or a landmark ``ct_points: (L,
    3)`` lies farther than ``tolerance_mm`` from the surface (mesh and landmarks in different
    units or frames).
    """
    extent = float(np.linalg.norm(np.ptp(surface.vertices, axis=0)))
    low, high = SURFACE_EXTENT_MM
    if not low <= extent <= high:
        raise ValueError(
            f"{surface_path}: the CT surface is {extent:.4g} units across (bounding-box "
            f"diagonal), outside {low:g}..{high:g} mm: CT surfaces must be in millimetres; "
            "rescale the mesh (e.g. x1000 from metres, x0.001 from micrometres)"
        )
    distances = surface.distance(ct_points)
    far = int(np.argmax(distances))
    if distances[far] > tolerance_mm:
        raise ValueError(
            f"{landmarks_path}: landmark row {far + 1} lies {distances[far]:.4g} mm from the CT "
            f"surface {surface_path} (tolerance {tolerance_mm:g} mm, evaluation.ct."
            "landmark_tolerance_mm): surface and landmarks must both be in millimetres, in the "
            "same CT frame"
        )


def oriented_cloud(
    depth: np.ndarray, K: np.ndarray, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Back-projected points with normals of every usable pixel of ``depth: (H, W)``.

    Normals are the cross product of the image-space gradients (central differences) of the
    back-projected points, oriented toward the camera. A pixel is usable when it and its four
    neighbours are valid (``valid: (H, W)`` bool, default all) with finite positive depth.
    Returns ``points: (M, 3)``, unit ``normals: (M, 3)`` in the camera frame and
    ``pixels: (M, 2)`` (u, v).
    """
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth.shape}")
    good = np.isfinite(depth) & (depth > 0)
    if valid is not None:
        good &= valid.astype(bool)
    usable = ndimage.binary_erosion(good, structure=ndimage.generate_binary_structure(2, 1))
    points = backproject(np.where(good, depth, 1.0), K)  # HxWx3
    along_v, along_u = np.gradient(points, axis=(0, 1))
    normals = np.cross(along_u, along_v)
    normals *= np.where(np.sum(normals * points, axis=-1, keepdims=True) > 0, -1.0, 1.0)
    lengths = np.linalg.norm(normals, axis=-1)
    usable &= lengths > 0
    v, u = np.nonzero(usable)
    unit_normals = normals[v, u] / lengths[v, u, None]
    return points[v, u], unit_normals, np.stack([u, v], axis=1).astype(np.float64)


def sample_uniform(count: int, n_points: int, seed: int) -> np.ndarray:
    """Indices of ``n_points`` of ``count`` items drawn uniformly without replacement (sorted)."""
    if count < n_points:
        raise ValueError(f"cannot sample {n_points} points from a cloud of {count} usable pixels")
    return np.sort(np.random.default_rng(seed).choice(count, size=n_points, replace=False))


def pixels_inside(pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Which of ``pixels: (L, 2)`` (u, v; pixel centres at integers) lie inside an image of
    ``shape`` ``(H, W)``, where bilinear reads have all four neighbours: ``(L,)`` bool."""
    height, width = shape
    u, v = pixels[:, 0], pixels[:, 1]
    return (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)


def landmark_points(depth: np.ndarray, K: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(L, 3)`` at landmark ``pixels: (L, 2)`` (u, v), bilinear depth.

    Pixel centres at integer coordinates (OpenCV). All four neighbours must have finite
    positive depth.
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    height, width = depth.shape
    u, v = pixels[:, 0], pixels[:, 1]
    inside = pixels_inside(pixels, depth.shape)
    if not inside.all():
        raise ValueError(f"landmark pixels outside the {width}x{height} image: {pixels[~inside]}")
    good = np.isfinite(depth) & (depth > 0)
    corners = [(np.floor(v), np.floor(u)), (np.floor(v), np.ceil(u))]
    corners += [(np.ceil(v), np.floor(u)), (np.ceil(v), np.ceil(u))]
    usable = np.all([good[r.astype(int), c.astype(int)] for r, c in corners], axis=0)
    if not usable.all():
        raise ValueError(f"landmark pixels without valid depth around them: {pixels[~usable]}")
    z = ndimage.map_coordinates(depth, [v, u], order=1, mode="nearest")
    rays = np.concatenate([pixels, np.ones((len(pixels), 1))], axis=1) @ np.linalg.inv(K).T
    return rays * z[:, None]


def _umeyama_similarity(source: np.ndarray, target: np.ndarray) -> Similarity:
    """Umeyama's least-squares similarity ``target ~ s R source + t`` of ``(L, 3)`` points."""
    scale, rotation, translation = umeyama(source, target)
    return Similarity(scale, rotation, translation)


TIE_TOLERANCE = 1e-3
"""Relative difference of two median distances below which :func:`robust_initial_alignment`
treats them as equal."""


def robust_initial_alignment(
    landmarks_cam: np.ndarray,
    ct_points: np.ndarray,
    surface: Surface,
    points: np.ndarray,
    leave_one_out: bool = True,
) -> LandmarkAlignment:
    """Initial similarity camera frame -> CT that one bad landmark cannot spoil.

    ``landmarks_cam: (L, 3)`` landmarks back-projected with the depth map, ``ct_points: (L,
    3)`` their CT points (mm), ``points: (N, 3)`` the frame's sampled cloud. The candidates are
    the Umeyama fit to all landmarks and, with ``leave_one_out`` and ``L >= 4``, each fit that
    leaves one landmark out. Each places the cloud on the surface and the one whose placed
    cloud lies closest to it (median distance) is kept: a landmark picked on the wrong tissue,
    or where the depth map is wrong, drags every fit that uses it off the surface, while the
    fit without it lies on it. The landmarks alone cannot tell which one is bad. A fit must be
    closer by more than :data:`TIE_TOLERANCE` (relative) to replace the one before it, so that
    exact landmarks keep every landmark.
    """
    fit = _umeyama_similarity(landmarks_cam, ct_points)
    distance_all = float(np.median(surface.distance(fit.apply(points))))
    best = LandmarkAlignment(fit, None, distance_all, distance_all)
    if not leave_one_out or len(landmarks_cam) < 4:
        return best
    for left_out in range(len(landmarks_cam)):
        used = np.arange(len(landmarks_cam)) != left_out
        candidate = _umeyama_similarity(landmarks_cam[used], ct_points[used])
        distance = float(np.median(surface.distance(candidate.apply(points))))
        if distance < (1.0 - TIE_TOLERANCE) * best.median_distance_mm:
            best = LandmarkAlignment(candidate, left_out, distance, distance_all)
    return best


def orient_surface(
    surface: Surface, points: np.ndarray, normals: np.ndarray
) -> tuple[Surface, bool]:
    """``surface`` with face normals agreeing with the oriented cloud, and whether it flipped.

    ``points, normals: (N, 3)`` already roughly aligned with the surface. Depth-map normals
    face the camera, which lies in the cavity, so matched face normals must face the cavity
    too; the winding is reversed when the mean agreement is negative.
    """
    _, triangle_ids = surface.closest(points)
    agreement = float(np.mean(np.sum(surface.face_normals[triangle_ids] * normals, axis=1)))
    if agreement >= 0:
        return surface, False
    log.warning("surface normals face away from the cavity (mean cosine %.2f): flipped", agreement)
    return surface.flipped(), True


def residual_mm(surface: Surface, points: np.ndarray) -> float:
    """Residual error: mean distance of ``points: (N, 3)`` to their closest surface points."""
    return float(surface.distance(points).mean())


def target_registration_error(registered: np.ndarray, truth: np.ndarray) -> float:
    """Mean distance between ``registered: (N, 3)`` points and their true places ``(N, 3)``."""
    return float(np.linalg.norm(registered - truth, axis=1).mean())


def true_points(
    true_depth: np.ndarray, K: np.ndarray, world_from_cam: np.ndarray, pixels: np.ndarray
) -> np.ndarray:
    """True CT-frame points ``(N, 3)`` seen at integer ``pixels: (N, 2)`` (synthetic truth)."""
    u, v = pixels[:, 0].astype(int), pixels[:, 1].astype(int)
    return transform(world_from_cam, backproject(true_depth, K)[v, u])


def evaluate_frame(
    depth: np.ndarray,
    K: np.ndarray,
    surface: Surface,
    landmark_pixels: np.ndarray,
    landmark_ct_points: np.ndarray,
    valid: np.ndarray | None = None,
    n_points: int = 3000,
    seed: int = 0,
    options: ImlopOptions | None = None,
    truth: tuple[np.ndarray, np.ndarray] | None = None,
    leave_one_out: bool = True,
) -> CtFrameResult:
    """Register one depth map to the CT surface and measure the residual error.

    ``depth: (H, W)`` z-depth (any scale), ``K: (3, 3)``, ``valid: (H, W)`` field-of-view mask,
    ``landmark_pixels: (L, 2)`` and ``landmark_ct_points: (L, 3)`` (mm). ``truth`` is the
    synthetic ``(true_depth: (H, W) mm, world_from_cam: (4, 4))`` for the true TRE.
    ``leave_one_out``: see :func:`robust_initial_alignment`.
    """
    points, normals, pixels = oriented_cloud(depth, K, valid)
    chosen = sample_uniform(len(points), n_points, seed)
    points, normals, pixels = points[chosen], normals[chosen], pixels[chosen]
    landmarks_cam = landmark_points(depth, K, landmark_pixels)
    alignment = robust_initial_alignment(
        landmarks_cam, landmark_ct_points, surface, points, leave_one_out
    )
    initial = alignment.similarity
    aligned = initial.apply(points)
    surface, flipped = orient_surface(surface, aligned, normals @ initial.rotation.T)
    registration = register(points, normals, surface, initial, options)
    registered = registration.similarity.apply(points)
    tre = initial_tre = None
    if truth is not None:
        true_places = true_points(truth[0], K, truth[1], pixels)
        tre = target_registration_error(registered, true_places)
        initial_tre = target_registration_error(aligned, true_places)
    return CtFrameResult(
        residual_mm=residual_mm(surface, registered),
        tre_mm=tre,
        initial_residual_mm=residual_mm(surface, aligned),
        initial_tre_mm=initial_tre,
        registration=registration,
        alignment=alignment,
        pixels=pixels,
        points_cam=points,
        registered=registered,
        surface_flipped=flipped,
    )


def frame_summary(result: CtFrameResult) -> dict[str, float | int | bool | None]:
    """One tidy row of a frame's registration (stable names, see docs/evaluation.md)."""
    registration = result.registration
    return {
        "residual_mm": result.residual_mm,
        "tre_mm": result.tre_mm,
        "initial_residual_mm": result.initial_residual_mm,
        "initial_tre_mm": result.initial_tre_mm,
        "landmark_left_out": int(result.alignment.left_out is not None),
        "scale": registration.scale,
        "scale_change": registration.scale / result.alignment.similarity.scale - 1.0,
        "rotation_change_deg": rotation_angle_deg(
            registration.rotation @ result.alignment.similarity.rotation.T
        ),
        "iterations": registration.iterations,
        "converged": registration.converged,
        "rotation_bound_active": registration.rotation_bound_active,
        "scale_bound_active": registration.scale_bound_active,
        "translation_bound_active": registration.translation_bound_active,
        "sigma_mm": float(np.sqrt(registration.sigma2)),
        "kappa": registration.kappa,
        "inlier_fraction": registration.inlier_fraction,
        "surface_flipped": result.surface_flipped,
    }


def write_registered_clouds(
    path: str | os.PathLike, frames: Sequence[int], results: Sequence[CtFrameResult]
) -> None:
    """Write the registered clouds of one video to one ``.npz`` (atomically).

    Arrays: ``frame (F,)``, ``registered (F, N, 3)`` CT mm, ``points_cam (F, N, 3)``,
    ``pixels (F, N, 2)``, ``inlier (F, N)``, ``ct_from_cam (F, 4, 4)`` (the similarity
    ``[[s R, t], [0, 1]]``), ``initial_ct_from_cam (F, 4, 4)``, ``residual_mm (F,)``.
    """
    path = Path(path)
    arrays = {
        "frame": np.asarray(frames, dtype=np.int64),
        "registered": np.stack([r.registered for r in results]),
        "points_cam": np.stack([r.points_cam for r in results]),
        "pixels": np.stack([r.pixels for r in results]),
        "inlier": np.stack([r.registration.inliers for r in results]),
        "ct_from_cam": np.stack([r.registration.similarity.matrix() for r in results]),
        "initial_ct_from_cam": np.stack([r.alignment.similarity.matrix() for r in results]),
        "residual_mm": np.array([r.residual_mm for r in results]),
    }
    with atomic_path(path) as temporary:
        np.savez_compressed(temporary, **arrays)


def read_first_registered_cloud(path: str | os.PathLike) -> tuple[int, np.ndarray] | None:
    """The first frame of a file of :func:`write_registered_clouds` and its ``registered (N, 3)``
    cloud (CT mm); None when the file holds no frame."""
    with np.load(path) as clouds:
        if len(clouds["frame"]) == 0:
            return None
        return int(clouds["frame"][0]), clouds["registered"][0]
