"""Reading and writing frame sequences and images as uint8 RGB arrays (OpenCV; video files
through FFmpeg).

A *source* is either a video file or a folder of numbered frames (``.png``, ``.jpg``,
``.jpeg``). A frame's **source index** is its position in a video (from 0), or the number in its
file name in a folder (the last run of digits: ``00004584.jpg`` -> 4584, ``frame_12.png`` -> 12);
a folder's frames are taken in the order of these numbers, and images without a number in their
name (e.g. a mask lying beside the frames) are not frames, nor are hidden files (names starting
with ``.``, e.g. the ``._00004584.jpg`` metadata files macOS writes on other file systems), which
are skipped with a log line. A *segment* ``start, end, stride`` takes the frames with
``start <= index < end`` (``start`` inclusive, ``end`` exclusive; ``end = None``: to the last
frame), then every ``stride``-th of them from the first. A segment that holds no frame (outside
the frames, or in a gap of a folder's numbering) or whose ``end`` reaches past the last frame
(``end > last + 1``) is an error, as are a folder without frames and frames of different sizes.

A frame file that does not decode, or decodes only in part, is an error naming it
(:func:`read_image_file`): OpenCV returns ``None`` for a damaged PNG, but decodes a truncated JPEG
to its end with grey and only prints a warning, so a JPEG must end its last scan with the end of
image marker.

Frames are ``(H, W, 3)`` uint8 in **RGB** order (OpenCV itself uses BGR; the conversion
happens here only).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "FRAME_SUFFIXES",
    "frame_files",
    "iter_frames",
    "read_frames",
    "read_image_file",
    "write_image",
    "write_video",
]

log = logging.getLogger(__name__)

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
_NUMBER = re.compile(r"(\d+)(?!.*\d)")
_JPEG_START, _JPEG_SCAN, _JPEG_END = b"\xff\xd8", b"\xff\xda", b"\xff\xd9"


def _is_truncated_jpeg(data: bytes) -> bool:
    """Whether JPEG ``data`` lacks the end-of-image marker after its last start of scan.

    Neither marker can occur inside entropy-coded data (a 0xFF byte there is followed by 0 or a
    restart marker), so a file cut anywhere in or before its last scan has no end marker after
    that scan; bytes after the end marker (e.g. a maker's trailer) do no harm."""
    return data.startswith(_JPEG_START) and data.rfind(_JPEG_END) < data.rfind(_JPEG_SCAN)


def read_image_file(
    path: str | os.PathLike,
    flags: int = cv2.IMREAD_COLOR,
    what: str = "image",
    remedy: str = "copy it again from its source",
) -> np.ndarray:
    """The image ``path`` as OpenCV decodes it with ``flags`` (BGR, or gray with
    ``cv2.IMREAD_GRAYSCALE``); ``ValueError`` naming the ``what`` (e.g. ``"frame"``), the file
    and ``remedy`` when it cannot be read, does not decode or is a truncated JPEG (module
    docstring)."""
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise ValueError(f"{what} {path} cannot be read: {error.strerror}") from None
    if _is_truncated_jpeg(data):
        raise ValueError(
            f"{what} {path} is a truncated JPEG (no end-of-image marker after its last scan); "
            f"{remedy}"
        )
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise ValueError(
            f"{what} {path} cannot be read as an image (not a PNG, JPEG or BMP file, or a "
            f"damaged one); {remedy}"
        )
    return image


def frame_files(folder: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(source index, path)`` of the frames of a folder, sorted by index (module docstring)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"frame folder {folder} does not exist")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in FRAME_SUFFIXES)
    hidden = [p.name for p in images if p.name.startswith(".")]
    if hidden:
        log.info(
            "frame folder %s: %d hidden image file(s) skipped, e.g. %s (macOS metadata?)",
            folder, len(hidden), hidden[0],
        )  # fmt: skip
    files = [p for p in images if not p.name.startswith(".")]
    if not files:
        raise ValueError(
            f"frame folder {folder} holds no .png or .jpg image; put the frames there "
            "or point the sheet at a video file"
        )
    matches = [(_NUMBER.search(path.stem), path) for path in files]
    numbered = sorted((int(match.group(1)), path) for match, path in matches if match)
    if not numbered:
        raise ValueError(
            f"frame folder {folder}: no image has a number in its name; name the frames by "
            "their index (e.g. 000042.png)"
        )
    indices = [index for index, _ in numbered]
    repeated = sorted({i for i in indices if indices.count(i) > 1})
    if repeated:
        raise ValueError(
            f"frame folder {folder}: several images carry the numbers {repeated[:5]}; "
            "give every frame its own number"
        )
    return numbered


def _video_frames(path: Path) -> Iterator[tuple[int, np.ndarray]]:
    """``(index, frame)`` of every frame of a video file."""
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise ValueError(
                f"video {path} cannot be opened by OpenCV/FFmpeg; re-encode it (e.g. H.264 .mp4)"
            )
        index = 0
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            yield index, cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
            index += 1
    finally:
        capture.release()
    if index == 0:
        raise ValueError(f"video {path} holds no readable frame; is the file empty or truncated?")


def _folder_frames(
    files: list[tuple[int, Path]],
) -> Iterator[tuple[int, np.ndarray]]:
    """``(index, frame)`` of the given frame files; all must have the size of the first."""
    size = None
    for index, path in files:
        image = read_image_file(path, what="frame")
        if size is None:
            size = image.shape[:2]
        elif image.shape[:2] != size:
            raise ValueError(
                f"frame {path} is {image.shape[1]}x{image.shape[0]} but the frames before it are "
                f"{size[1]}x{size[0]}; all frames of a folder must have one size"
            )
        yield index, cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def iter_frames(
    path: str | os.PathLike, start: int = 0, end: int | None = None, stride: int = 1
) -> Iterator[tuple[int, np.ndarray]]:
    """``(source index, (H, W, 3) uint8 RGB)`` of the segment ``start, end, stride`` of the video
    file or frame folder at ``path`` (module docstring), read one frame at a time."""
    path = Path(path)
    if stride < 1 or start < 0 or (end is not None and end <= start):
        raise ValueError(
            f"{path}: segment start {start}, end {end}, stride {stride} is empty or invalid; "
            "use 0 <= start < end and stride >= 1"
        )
    if path.is_dir():
        files = frame_files(path)
        first, last = files[0][0], files[-1][0]
        chosen = [(i, p) for i, p in files if i >= start and (end is None or i < end)]
        if not chosen and first <= start and end is not None and end <= last + 1:
            before = max(i for i, _ in files if i < start)
            after = min(i for i, _ in files if i >= start)
            raise ValueError(
                f"frame folder {path}: segment [{start}, {end}) falls in a gap of its numbering "
                f"(no frame between {before} and {after}); fix start/end in the video sheet"
            )
        if not chosen or (end is not None and end > last + 1):
            raise ValueError(
                f"frame folder {path}: segment [{start}, {end}) lies outside its frames "
                f"{first}..{last}; fix start/end in the video sheet"
            )
        yield from _folder_frames(chosen[::stride])
        return
    if not path.is_file():
        raise FileNotFoundError(f"video {path} does not exist; check the path in the video sheet")
    last = -1
    taken = 0
    for index, frame in _video_frames(path):
        last = index
        if end is not None and index >= end:
            break
        if index >= start:
            if taken % stride == 0:
                yield index, frame
            taken += 1
    if start > last or (end is not None and end > last + 1):
        raise ValueError(
            f"video {path}: segment [{start}, {end}) lies outside its frames 0..{last}; "
            "fix start/end in the video sheet"
        )


def read_frames(
    path: str | os.PathLike, start: int = 0, end: int | None = None, stride: int = 1
) -> np.ndarray:
    """The frames ``(N, H, W, 3)`` uint8 RGB of :func:`iter_frames` (all frames by default)."""
    return np.stack([frame for _, frame in iter_frames(path, start, end, stride)])


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> None:
    """Write RGB ``frames`` (each ``(H, W, 3)`` uint8) as an MPEG-4 Part 2 (``mp4v``) video.

    The encoding is lossy, like real endoscopic footage, and byte-deterministic. The container
    follows the file extension (use ``.mp4``).
    """
    writer, count = None, 0
    try:
        for frame in frames:
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"frames for {path} must be (H, W, 3) uint8, got {frame.shape}")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
                if not writer.isOpened():
                    raise OSError(f"OpenCV cannot write the video {path}; is the folder writable?")
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            count += 1
    finally:
        if writer is not None:
            writer.release()
    if writer is None:
        raise ValueError(f"no frames given for the video {path}")
    _check_written(path, count)


def _check_written(path: str | os.PathLike, count: int) -> None:
    """Raise ``OSError`` unless ``path`` reads back as a video of ``count`` frames.

    ``cv2.VideoWriter.write`` reports no error (a full disk leaves a short or empty file).
    """
    capture = cv2.VideoCapture(str(path))
    try:
        frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
    finally:
        capture.release()
    if frames != count:
        raise OSError(
            f"writing the video {path} failed: {frames} of {count} frames read back "
            "(disk full or folder not writable?)"
        )


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write ``image`` (``(H, W, 3)`` uint8 RGB or ``(H, W)`` uint8 gray) in the format of the
    extension of ``path``; raise ``OSError`` naming the file when OpenCV cannot (``cv2.imwrite``
    returns False instead of raising, e.g. on a full disk)."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"writing the image {path} failed (disk full or folder not writable?)")
