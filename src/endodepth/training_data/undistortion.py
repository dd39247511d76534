"""Undistortion of a video and its field-of-view mask (paper, "Data Preprocessing").

Frames are first resized to the processing resolution when one is set (``processing_width``;
``cv2.resize`` with ``INTER_AREA``, the camera by :func:`endodepth.camera.scaled_camera`:
:func:`processing_camera`, :func:`to_processing`), then resampled to a pinhole camera with the
(scaled) calibration's ``K`` (same size, same focal length and principal point: only the lens
distortion is removed; :func:`undistorted_camera`), with the maps of
:func:`endodepth.camera.undistortion_maps`. Frames of a camera without distortion (all
coefficients 0, e.g. footage undistorted already) are not resampled, only converted to PNG.
The black border of the endoscope is found from the video itself (pixels that stay dark in
every frame) unless the camera comes with a field-of-view mask (:func:`read_fov_mask`); either
is mapped into the undistorted image and eroded, so that SfM and the sparse data ignore it.
Pixels follow OpenCV.

Every mask file is read by :func:`read_mask`, with one rule: a pixel is inside the field of view
where its gray value is not 0 and at least half the mask's largest value (so 0/255, 0/1,
anti-aliased and JPEG-compressed masks all work). A field of view covering less than
:data:`MIN_FIELD_OF_VIEW` of the frame (an all-black or inverted mask, a video too dark to find
it in) is an error naming the file or video (:func:`check_field_of_view`).

On disk (one folder per video, written by the ``undistort`` stage)::

    images/000042.png   undistorted RGB frames, named by their source index (endodepth.video)
    fov_mask.png        uint8, 255 inside the eroded field of view, 0 outside
    camera.json         the pinhole camera of the frames (endodepth.camera format, distortion 0,
                        at the processing resolution)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np

from endodepth.atomic import atomic_path
from endodepth.camera import (
    Camera,
    read_camera,
    scaled_camera,
    undistortion_maps,
    write_camera,
)
from endodepth.options import StageOptions
from endodepth.video import read_image_file, write_image

__all__ = [
    "FRAME_NAME_DIGITS",
    "MIN_FIELD_OF_VIEW",
    "UndistortedFolder",
    "UndistortionOptions",
    "check_field_of_view",
    "frame_from_name",
    "frame_name",
    "is_distortion_free",
    "processing_camera",
    "raw_fov_mask",
    "read_fov_mask",
    "read_mask",
    "read_undistorted",
    "to_processing",
    "undistort_frame",
    "undistorted_camera",
    "undistorted_fov_mask",
    "write_undistorted",
]

FRAME_NAME_DIGITS = 6
MIN_FIELD_OF_VIEW = 0.05  # the least fraction of the frame a field of view may cover


@dataclass(frozen=True)
class UndistortionOptions(StageOptions):
    """Options of the ``undistort`` stage (config section ``undistort``, see the schema): every
    ``frame_step``-th frame, :func:`raw_fov_mask` and :func:`write_undistorted`."""

    section: ClassVar[str] = "undistort"

    frame_step: int = 1
    mask_threshold: int = 12
    mask_erosion_px: int = 3
    processing_width: int | None = None


def frame_name(frame: int) -> str:
    """File name of video frame ``frame``, e.g. ``000042.png``."""
    return f"{frame:0{FRAME_NAME_DIGITS}d}.png"


def frame_from_name(name: str) -> int:
    """Frame index of an image named by :func:`frame_name`."""
    return int(Path(name).stem)


def raw_fov_mask(frames: Iterable[np.ndarray], mask_threshold: int) -> np.ndarray:
    """Field of view ``(H, W)`` bool of raw frames ``(H, W, 3)`` uint8 RGB.

    A pixel is inside when its brightest value over all frames exceeds ``mask_threshold``; the
    largest connected region is kept and its holes are filled (dark tissue inside the view).
    """
    brightest: np.ndarray | None = None
    for frame in frames:
        gray = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        brightest = gray if brightest is None else np.maximum(brightest, gray)
    if brightest is None:
        raise ValueError("no frames to find the field of view from")
    bright = (brightest > mask_threshold).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
    if count < 2:
        raise ValueError(f"every pixel is darker than {mask_threshold} in every frame")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (labels == largest).astype(np.uint8)
    outside = region.copy()
    flood = np.zeros((region.shape[0] + 2, region.shape[1] + 2), np.uint8)
    for seed in _dark_border_seeds(region):
        cv2.floodFill(outside, flood, seed, 2)
    return outside != 2


def _dark_border_seeds(region: np.ndarray) -> list[tuple[int, int]]:
    """Border pixels (x, y) outside ``region``, the seeds of the outside flood fill."""
    height, width = region.shape
    border = [(x, 0) for x in range(width)] + [(x, height - 1) for x in range(width)]
    border += [(0, y) for y in range(height)] + [(width - 1, y) for y in range(height)]
    return [(x, y) for x, y in border if region[y, x] == 0]


def processing_camera(
    recorded: Camera, processing_width: int | None, source: str = "the camera"
) -> Camera:
    """The camera of the frames at the processing resolution: ``processing_width`` wide (``None``:
    as recorded), the height scaled alike and rounded, intrinsics by
    :func:`endodepth.camera.scaled_camera`. A width above the recorded one (an upscale, which
    invents pixels) is a ``ValueError`` naming ``source``, the camera's calibration."""
    if processing_width is None or processing_width == recorded.width:
        return recorded
    if processing_width > recorded.width:
        raise ValueError(
            f"{source}: processing_width {processing_width} is above the recorded frames' width "
            f"{recorded.width}; set the camera's processing_width (camera sheet, else "
            f"undistort.processing_width) to at most {recorded.width} or leave it empty"
        )
    height = max(1, round(recorded.height * processing_width / recorded.width))
    return scaled_camera(recorded, processing_width, height)


def to_processing(
    index: int, frame: np.ndarray, recorded: Camera, processing: Camera, source: str
) -> np.ndarray:
    """Frame ``index`` of ``source`` ``(H, W, 3)`` uint8, checked to have the ``recorded``
    camera's size and resized (``INTER_AREA``) to the ``processing`` camera's."""
    if frame.shape[:2] != (recorded.height, recorded.width):
        raise ValueError(
            f"{source}: frame {index} is {frame.shape[1]}x{frame.shape[0]} but its camera is "
            f"{recorded.width}x{recorded.height} (calibration or intrinsics file); "
            "check the video's camera in the video sheet"
        )
    if processing.width == recorded.width and processing.height == recorded.height:
        return frame
    size = (processing.width, processing.height)
    return cv2.resize(frame, size, interpolation=cv2.INTER_AREA)


def check_field_of_view(mask: np.ndarray, source: str, remedy: str) -> None:
    """``ValueError`` naming ``source`` and ``remedy`` when the field of view ``mask: (H, W)``
    bool covers less than :data:`MIN_FIELD_OF_VIEW` of the frame."""
    if mask.mean() < MIN_FIELD_OF_VIEW:
        raise ValueError(
            f"{source}: the field of view covers {100 * mask.mean():.1f} % of the frame, less "
            f"than {100 * MIN_FIELD_OF_VIEW:.0f} %; {remedy}"
        )


def read_mask(path: str | Path) -> np.ndarray:
    """The field of view ``(H, W)`` bool of the mask image ``path`` (the one rule of the module
    docstring), checked by :func:`check_field_of_view`; ``ValueError`` naming the file."""
    image = read_image_file(path, cv2.IMREAD_GRAYSCALE, what="field-of-view mask")
    inside = image >= max(1, math.ceil(image.max() / 2))
    remedy = "inside is where a mask is at least half its largest value: black or inverted?"
    check_field_of_view(inside, f"field-of-view mask {path}", remedy)
    return inside


def read_fov_mask(path: str | Path, recorded: Camera, processing: Camera) -> np.ndarray:
    """A given field-of-view mask ``(H, W)`` bool of the recorded frames (:func:`read_mask`),
    checked for size and resized to the ``processing`` camera's (inside where over half the
    area is)."""
    inside = read_mask(path)
    if inside.shape != (recorded.height, recorded.width):
        raise ValueError(
            f"field-of-view mask {path} is {inside.shape[1]}x{inside.shape[0]} but the camera's "
            f"frames are {recorded.width}x{recorded.height}; give the mask of the recorded frames"
        )
    if inside.shape != (processing.height, processing.width):
        size = (processing.width, processing.height)
        inside = cv2.resize(inside.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
    return inside


def is_distortion_free(camera: Camera) -> bool:
    """Whether every distortion coefficient of ``camera`` is 0 (frames need no resampling)."""
    return not any(camera.distortion)


def undistorted_camera(raw: Camera) -> Camera:
    """The pinhole camera of the undistorted frames: ``raw``'s size and ``K``, no distortion."""
    return Camera.pinhole(raw.K, raw.width, raw.height)


def undistort_frame(frame: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Undistorted ``(H, W, 3)`` uint8 of a raw frame, bilinear, black outside the sensor."""
    return cv2.remap(frame, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def undistorted_fov_mask(
    raw_mask: np.ndarray, maps: tuple[np.ndarray, np.ndarray] | None, erosion_px: int
) -> np.ndarray:
    """The field of view ``(H, W)`` bool in the undistorted image, eroded by ``erosion_px``.

    A pixel is kept when its whole bilinear footprint in the raw image is inside ``raw_mask``
    (and inside the sensor), then the mask is eroded with a disc of radius ``erosion_px``.
    ``maps = None``: a distortion-free camera, the raw mask is only eroded.
    """
    if maps is None:
        mask = raw_mask.astype(np.uint8)
    else:
        inside = cv2.remap(
            raw_mask.astype(np.float32), maps[0], maps[1], cv2.INTER_LINEAR, cv2.BORDER_CONSTANT
        )
        mask = (inside > 0.999).astype(np.uint8)
    if erosion_px > 0:
        size = 2 * erosion_px + 1
        mask = cv2.erode(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    return mask.astype(bool)


@dataclass(frozen=True)
class UndistortedFolder:
    """Paths and camera of an ``undistort`` stage folder (see the module docstring)."""

    folder: Path

    @property
    def images(self) -> Path:
        return self.folder / "images"

    @property
    def mask_path(self) -> Path:
        return self.folder / "fov_mask.png"

    @property
    def camera_path(self) -> Path:
        return self.folder / "camera.json"

    def image_names(self) -> list[str]:
        """Frame image names, sorted by frame index."""
        return sorted((p.name for p in self.images.glob("*.png")), key=frame_from_name)

    def camera(self) -> Camera:
        """The pinhole camera of the frames (OpenCV pixels)."""
        return read_camera(self.camera_path)

    def mask(self) -> np.ndarray:
        """Eroded field of view ``(H, W)`` bool (:func:`read_mask`)."""
        return read_mask(self.mask_path)

    def read_image(self, name: str) -> np.ndarray:
        """Frame ``(H, W, 3)`` uint8 RGB; ``ValueError`` naming the file when it is damaged."""
        remedy = "rerun the undistort stage for this video"
        image = read_image_file(self.images / name, what="undistorted frame", remedy=remedy)
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def check(self) -> None:
        """Raise ``FileNotFoundError`` naming what is missing from the folder."""
        missing = [p.name for p in (self.mask_path, self.camera_path) if not p.is_file()]
        if not self.images.is_dir() or not self.image_names():
            missing.append("images/*.png")
        if missing:
            raise FileNotFoundError(
                f"{self.folder} is not an undistort folder: missing {', '.join(missing)}; "
                "rerun the undistort stage for this video"
            )


def write_undistorted(
    folder: str | Path,
    frames: Iterable[tuple[int, np.ndarray]],
    raw: Camera,
    raw_mask: np.ndarray,
    mask_erosion_px: int,
) -> int:
    """Undistort ``(frame index, (H, W, 3) uint8 RGB)`` pairs of the ``raw`` camera (its
    calibration at the processing resolution, :func:`processing_camera`) into ``folder``, with
    ``raw_mask`` the field of view of the raw frames; returns the count. A distortion-free
    ``raw`` camera's frames are written as they are.

    Writes the layout of the module docstring into a temporary sibling folder, renamed to
    ``folder`` (which must not exist) when complete; on any failure (e.g. a full disk: every
    write is checked) the temporary folder is removed and nothing is left at ``folder``.
    """
    folder = Path(folder)
    if folder.exists():
        raise FileExistsError(f"{folder} exists already; remove it to undistort again")
    pinhole = undistorted_camera(raw)
    maps = None if is_distortion_free(raw) else undistortion_maps(raw, pinhole)
    count = 0
    with atomic_path(folder) as temporary:
        out = UndistortedFolder(temporary)
        out.images.mkdir(parents=True)
        for index, frame in frames:
            if frame.shape[:2] != (raw.height, raw.width):
                raise ValueError(
                    f"frame {index} is {frame.shape[1]}x{frame.shape[0]} but the camera was "
                    f"calibrated at {raw.width}x{raw.height}"
                )
            image = frame if maps is None else undistort_frame(frame, maps)
            write_image(out.images / frame_name(index), image)
            count += 1
        if count == 0:
            raise ValueError(f"no frames to undistort into {folder}")
        mask = undistorted_fov_mask(raw_mask, maps, mask_erosion_px)
        write_image(out.mask_path, mask.astype(np.uint8) * 255)
        write_camera(out.camera_path, pinhole)
    return count


def read_undistorted(folder: str | Path) -> UndistortedFolder:
    """Open and check an ``undistort`` stage folder."""
    undistorted = UndistortedFolder(Path(folder))
    undistorted.check()
    return undistorted
