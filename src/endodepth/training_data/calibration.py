"""Calibration of an endoscope camera (paper, "Data Preprocessing"): from a checkerboard
recording, or from a known intrinsics file.

The calibration recording of a camera (a video or a folder of photos, camera sheet column
``calibration``) shows that camera's planar checkerboard (:class:`Checkerboard`, sheet columns
``board_columns, board_rows, square_mm``). Frames where the whole board is
found give sub-pixel corners; ``cv2.calibrateCamera`` then estimates the pinhole intrinsics ``K``
and the radial-tangential distortion ``[k1, k2, p1, p2, k3]`` (OpenCV's model, the one of
:mod:`endodepth.camera`; ``k3`` fixed to 0 unless asked for). Pixels follow OpenCV (centre of the
top-left pixel at (0, 0)).

A camera with known intrinsics (sheet column ``intrinsics``, :func:`endodepth.camera.read_intrinsics`)
needs no checkerboard: :func:`known_calibration`.

``calibration.json`` (written by the calibrate stage) is the camera file of
:mod:`endodepth.camera` (``width, height, K, distortion``) plus the fit's figures ``rms_px,
views_used, boards_found, frames_read`` (:data:`CALIBRATION_SCHEMA`), all ``null`` for known
intrinsics.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np

from endodepth.camera import CAMERA_SCHEMA, Camera, read_description, write_description
from endodepth.options import StageOptions

__all__ = [
    "CALIBRATION_SCHEMA",
    "Calibration",
    "CalibrationError",
    "CalibrationOptions",
    "Checkerboard",
    "board_points",
    "calibrate_camera",
    "find_board",
    "known_calibration",
    "load_calibration",
    "save_calibration",
]

log = logging.getLogger(__name__)

SUBPIXEL_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
_COUNT = {"type": ["integer", "null"], "minimum": 0}
CALIBRATION_SCHEMA = CAMERA_SCHEMA | {
    "title": "calibration file (calibration.json)",
    "required": CAMERA_SCHEMA["required"] + ["rms_px", "views_used", "boards_found", "frames_read"],
    "properties": CAMERA_SCHEMA["properties"]
    | {
        "rms_px": {"type": ["number", "null"], "minimum": 0},
        "views_used": _COUNT,
        "boards_found": _COUNT,
        "frames_read": _COUNT,
    },
}


class CalibrationError(RuntimeError):
    """The calibration video cannot calibrate the camera (too few boards found)."""


@dataclass(frozen=True)
class Checkerboard:
    """A camera's checkerboard: inner corners ``(columns, rows)`` as OpenCV counts them and the
    side of a square in mm (camera sheet columns ``board_columns, board_rows, square_mm``)."""

    inner_corners: tuple[int, int]
    square_mm: float


@dataclass(frozen=True)
class CalibrationOptions(StageOptions):
    """Options of :func:`calibrate_camera` (config section ``calibration``, see the schema)."""

    section: ClassVar[str] = "calibration"

    detector: str = "classic"
    frame_step: int = 1
    min_views: int = 8
    max_views: int = 40
    fix_k3: bool = True
    fix_tangential: bool = False


@dataclass(frozen=True)
class Calibration:
    """Intrinsics of one camera, from its checkerboard recording or a known intrinsics file.

    Attributes:
        camera: the lens (image size, ``K``, ``[k1, k2, p1, p2, k3]``; no field of view).
        rms_px: RMS reprojection error of the board corners, pixels (``None``: known intrinsics).
        views_used: number of frames with a board used in the fit (``None`` likewise).
        boards_found: number of frames where the board was found (``None`` likewise).
        frames_read: number of frames searched (``None`` likewise).
    """

    camera: Camera
    rms_px: float | None = None
    views_used: int | None = None
    boards_found: int | None = None
    frames_read: int | None = None

    def to_dict(self) -> dict:
        """JSON-ready description (the ``calibration.json`` format, :data:`CALIBRATION_SCHEMA`)."""
        return self.camera.to_dict() | {
            "rms_px": self.rms_px,
            "views_used": self.views_used,
            "boards_found": self.boards_found,
            "frames_read": self.frames_read,
        }

    @classmethod
    def from_dict(cls, description: dict) -> Calibration:
        """Inverse of :meth:`to_dict`."""
        return cls(
            camera=Camera.from_dict(description),
            rms_px=description["rms_px"],
            views_used=description["views_used"],
            boards_found=description["boards_found"],
            frames_read=description["frames_read"],
        )


def board_points(inner_corners: tuple[int, int], square_mm: float) -> np.ndarray:
    """Board-frame corner positions ``(C * R, 3)`` float32 in mm, z = 0, in OpenCV's order."""
    columns, rows = inner_corners
    grid = np.mgrid[0:columns, 0:rows].T.reshape(-1, 2)
    return np.concatenate([grid * square_mm, np.zeros((len(grid), 1))], axis=1).astype(np.float32)


def find_board(
    image: np.ndarray, inner_corners: tuple[int, int], detector: str = "classic"
) -> np.ndarray | None:
    """Sub-pixel checkerboard corners ``(C * R, 2)`` float32 of ``image: (H, W[, 3])`` uint8.

    ``detector = "classic"`` finds the board with ``cv2.findChessboardCorners`` and refines the
    corners with ``cv2.cornerSubPix`` in a window scaled to the corner spacing (the most accurate
    on the synthetic boards); ``"sb"`` uses the sector-based ``cv2.findChessboardCornersSB`` in
    its accuracy mode, sub-pixel by itself (more accurate on the real capsule photos, finds
    boards in harder images). Returns ``None`` when the whole board is not found.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    pattern = (int(inner_corners[0]), int(inner_corners[1]))
    if detector == "sb":
        flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
        return corners.reshape(-1, 2) if found else None
    if detector != "classic":
        raise ValueError(f"unknown board detector {detector!r}; use 'classic' or 'sb'")
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not found:
        return None
    corners = corners.reshape(-1, 2)
    spacing = np.min(np.linalg.norm(np.diff(corners, axis=0), axis=1))
    half_window = int(np.clip(spacing * 0.4, 2, 11))
    refined = cv2.cornerSubPix(
        gray,
        corners.reshape(-1, 1, 2).copy(),
        (half_window, half_window),
        (-1, -1),
        SUBPIXEL_CRITERIA,
    )
    return refined.reshape(-1, 2)


def _spread_views(count: int, max_views: int) -> np.ndarray:
    """Indices of ``min(count, max_views)`` views evenly spread over ``count``."""
    if count <= max_views:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, max_views).round().astype(int))


def calibrate_camera(
    frames: Iterable[np.ndarray],
    board: Checkerboard,
    options: CalibrationOptions,
    source: str = "calibration video",
) -> Calibration:
    """Calibrate a camera from checkerboard frames ``(H, W[, 3])`` uint8 (RGB or gray).

    Boards are searched in every ``frame_step``-th frame with :func:`find_board`
    (``detector``); at most ``max_views`` of the found ones, evenly spread over the video, enter
    ``cv2.calibrateCamera``. Raises :class:`CalibrationError` naming ``source`` when fewer than
    ``min_views`` boards are found.
    """
    inner_corners, min_views = board.inner_corners, options.min_views
    all_corners: list[np.ndarray] = []
    frames_read = 0
    size: tuple[int, int] | None = None
    for image in itertools.islice(frames, 0, None, options.frame_step):
        frames_read += 1
        size = (image.shape[1], image.shape[0])
        corners = find_board(image, inner_corners, options.detector)
        if corners is not None:
            all_corners.append(corners)
        if frames_read % 50 == 0:
            log.info("searched %d frames, %d boards found", frames_read, len(all_corners))
    if size is None:
        raise CalibrationError(f"{source}: no frame could be read; check that the video is valid")
    if len(all_corners) < min_views:
        raise CalibrationError(
            f"{source}: the {inner_corners[0]}x{inner_corners[1]} checkerboard was found in "
            f"{len(all_corners)} of {frames_read} frames, at least {min_views} are needed; "
            "check the camera's board_columns and board_rows in the camera sheet or film the "
            "board from more viewpoints"
        )
    chosen = [all_corners[i] for i in _spread_views(len(all_corners), options.max_views)]
    flags = (cv2.CALIB_FIX_K3 if options.fix_k3 else 0) | (
        cv2.CALIB_ZERO_TANGENT_DIST if options.fix_tangential else 0
    )
    object_points = [board_points(inner_corners, board.square_mm)] * len(chosen)
    rms, K, distortion, _, _ = cv2.calibrateCamera(
        object_points, [c.reshape(-1, 1, 2).copy() for c in chosen], size, None, None, flags=flags
    )
    log.info(
        "%s: %d boards in %d frames, %d views used, RMS %.3f px",
        source,
        len(all_corners),
        frames_read,
        len(chosen),
        rms,
    )
    lens = np.asarray(distortion, dtype=np.float64).reshape(-1)[:5]
    return Calibration(
        camera=Camera(
            width=size[0],
            height=size[1],
            fx=float(K[0, 0]),
            fy=float(K[1, 1]),
            cx=float(K[0, 2]),
            cy=float(K[1, 2]),
            distortion=tuple(float(d) for d in lens),
        ),
        rms_px=float(rms),
        views_used=len(chosen),
        boards_found=len(all_corners),
        frames_read=frames_read,
    )


def known_calibration(camera: Camera) -> Calibration:
    """The calibration of a camera with known intrinsics (no fit, no figures)."""
    return Calibration(camera=camera)


def save_calibration(path: str | Path, calibration: Calibration) -> None:
    """Write ``calibration`` as JSON to ``path`` atomically."""
    write_description(path, calibration.to_dict())


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration written by :func:`save_calibration`; ``ValueError`` naming the file
    when it is missing or invalid."""
    description = read_description(path, CALIBRATION_SCHEMA, "rerun the calibrate stage")
    return Calibration.from_dict(description)
