"""Reading and writing videos and frame images as uint8 RGB arrays (OpenCV, FFmpeg backend).

Frames are ``(N, H, W, 3)`` uint8 in **RGB** order (OpenCV itself uses BGR; the conversion
happens here only).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

__all__ = ["read_frames", "write_image", "write_video"]


def read_frames(path: str | os.PathLike) -> np.ndarray:
    """All frames ``(N, H, W, 3)`` uint8 RGB of the video at ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video {path} does not exist; check the path in the video sheet")
    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        if not capture.isOpened():
            raise ValueError(
                f"video {path} cannot be opened by OpenCV/FFmpeg; re-encode it (e.g. H.264 .mp4)"
            )
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    finally:
        capture.release()
    if not frames:
        raise ValueError(f"video {path} holds no readable frame; is the file empty or truncated?")
    return np.stack(frames)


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
