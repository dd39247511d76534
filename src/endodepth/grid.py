"""The grid mapping: raw video pixels -> undistorted -> cropped -> network grid, and back.

The ``undistort`` stage resamples a raw (distorted) frame to a pinhole camera with the
calibration's ``K``; the ``sparse_data`` stage crops the undistorted frame to a box around the
field of view and resizes the box to the network grid ``height x width``. A
:class:`GridMapping` holds what these steps need (the raw camera, the undistorted camera, the crop
box, the network grid's pinhole camera) and maps pixel coordinates through them. The sparse_data stage writes it
(``sparse/grid.json``, :func:`write_grid`); evaluation reads it (:func:`read_grid`).

Pixels follow OpenCV throughout: the centre of the top-left pixel is (0, 0), ``u`` to the
right, ``v`` down; so a resize by ``s`` maps ``u`` to ``(u + 0.5) s - 0.5``. Coordinates are
``uv: (N, 2)`` float64 (``(..., 2)`` where said).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from endodepth.camera import (
    CAMERA_SCHEMA,
    PIXEL_CONVENTION,
    Camera,
    distort,
    read_description,
    write_description,
)

__all__ = ["GRID_SCHEMA", "CropBox", "GridMapping", "crop_intrinsics", "read_grid", "write_grid"]

_SIZE = {"type": "integer", "minimum": 1}
_CAMERA = {key: value for key, value in CAMERA_SCHEMA.items() if key != "$schema"}
GRID_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "grid file (grid.json, endodepth.grid.GridMapping)",
    "type": "object",
    "required": ["raw_camera", "undistorted_camera", "crop", "network_camera"],
    "properties": {
        "pixel_convention": {"const": PIXEL_CONVENTION},
        "raw_camera": _CAMERA,
        "undistorted_camera": _CAMERA,
        "crop": {
            "type": "object",
            "description": "box [x0, x0 + width) x [y0, y0 + height) of the undistorted image",
            "required": ["x0", "y0", "width", "height"],
            "properties": {
                "x0": {"type": "integer", "minimum": 0},
                "y0": {"type": "integer", "minimum": 0},
                "width": _SIZE,
                "height": _SIZE,
            },
        },
        "network_camera": _CAMERA,
    },
}


@dataclass(frozen=True)
class CropBox:
    """Pixel rectangle ``[x0, x0 + width) x [y0, y0 + height)`` of the undistorted image."""

    x0: int
    y0: int
    width: int
    height: int


def crop_intrinsics(K: np.ndarray, box: CropBox, height: int, width: int) -> np.ndarray:
    """``K: (3, 3)`` after cropping to ``box`` and resizing to ``height x width``.

    With OpenCV pixel centres a resize by ``s`` maps ``u`` to ``(u + 0.5) s - 0.5``.
    """
    sx, sy = width / box.width, height / box.height
    adjusted = np.array(K, dtype=np.float64)
    adjusted[0, 0], adjusted[1, 1] = K[0, 0] * sx, K[1, 1] * sy
    adjusted[0, 2] = (K[0, 2] - box.x0 + 0.5) * sx - 0.5
    adjusted[1, 2] = (K[1, 2] - box.y0 + 0.5) * sy - 0.5
    return adjusted


@dataclass(frozen=True)
class GridMapping:
    """How the network grid ``height x width`` relates to a raw video frame.

    Attributes:
        raw: the calibrated camera of the raw frames (with distortion).
        undistorted: the pinhole camera of the undistorted frames.
        crop: the box of the undistorted image that is resized to the network grid.
        network: the pinhole camera of the network grid (training resolution): the camera of
            the sparse data (``sparse/camera.json``), so that the mapping and the network's
            intrinsics agree to the last bit.
    """

    raw: Camera
    undistorted: Camera
    crop: CropBox
    network: Camera

    @property
    def height(self) -> int:
        return self.network.height

    @property
    def width(self) -> int:
        return self.network.width

    @property
    def network_K(self) -> np.ndarray:
        """Pinhole matrix ``(3, 3)`` of the network grid."""
        return self.network.K

    @property
    def _origin(self) -> np.ndarray:
        return np.array([self.crop.x0, self.crop.y0], dtype=np.float64)

    def undistorted_from_raw(self, uv: np.ndarray) -> np.ndarray:
        """Raw pixels ``(N, 2)`` -> undistorted pixels (``cv2.undistortPoints`` with its default
        5 iterations: within 0.05 px of the exact inverse in the corners of a strong lens)."""
        points = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        distortion = np.asarray(self.raw.distortion, dtype=np.float64)
        return cv2.undistortPoints(points, self.raw.K, distortion, P=self.undistorted.K)[:, 0]

    def raw_from_undistorted(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted pixels ``(..., 2)`` -> raw pixels (the lens model, :func:`distort`)."""
        K, raw_K = self.undistorted.K, self.raw.K
        normalised = (uv - K[:2, 2]) / np.diag(K)[:2]
        distorted = distort(normalised, np.asarray(self.raw.distortion))
        return distorted * np.diag(raw_K)[:2] + raw_K[:2, 2]

    def network_from_undistorted(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted pixels ``(..., 2)`` -> network-grid pixels: the crop and resize, written as
        the affine map between the two pinhole cameras, ``K_network K_undistorted^-1``."""
        K, K_net = self.undistorted.K, self.network_K
        return (uv - K[:2, 2]) * (np.diag(K_net)[:2] / np.diag(K)[:2]) + K_net[:2, 2]

    def undistorted_from_network(self, uv: np.ndarray) -> np.ndarray:
        """Network-grid pixels ``(..., 2)`` -> undistorted pixels (inverse of the above)."""
        K, K_net = self.undistorted.K, self.network_K
        return (uv - K_net[:2, 2]) * (np.diag(K)[:2] / np.diag(K_net)[:2]) + K[:2, 2]

    def cropped_from_undistorted(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted pixels ``(..., 2)`` -> pixels of the crop box."""
        return uv - self._origin

    def undistorted_from_cropped(self, uv: np.ndarray) -> np.ndarray:
        """Pixels of the crop box ``(..., 2)`` -> undistorted pixels."""
        return uv + self._origin

    def network_from_cropped(self, uv: np.ndarray) -> np.ndarray:
        """Pixels of the crop box ``(..., 2)`` -> network-grid pixels (the resize)."""
        return self.network_from_undistorted(self.undistorted_from_cropped(uv))

    def cropped_from_network(self, uv: np.ndarray) -> np.ndarray:
        """Network-grid pixels ``(..., 2)`` -> pixels of the crop box."""
        return self.cropped_from_undistorted(self.undistorted_from_network(uv))

    def network_from_raw(self, uv: np.ndarray) -> np.ndarray:
        """Raw pixels ``(N, 2)`` (e.g. landmarks picked on a video frame) -> network grid."""
        return self.network_from_undistorted(self.undistorted_from_raw(uv))

    def raw_from_network(self, uv: np.ndarray) -> np.ndarray:
        """Network-grid pixels ``(..., 2)`` -> raw pixels."""
        return self.raw_from_undistorted(self.undistorted_from_network(uv))

    def to_dict(self) -> dict:
        """JSON-ready description, the ``grid.json`` format (:data:`GRID_SCHEMA`)."""
        crop = self.crop
        return {
            "pixel_convention": PIXEL_CONVENTION,
            "raw_camera": self.raw.to_dict(),
            "undistorted_camera": self.undistorted.to_dict(),
            "crop": {"x0": crop.x0, "y0": crop.y0, "width": crop.width, "height": crop.height},
            "network_camera": self.network.to_dict(),
        }

    @classmethod
    def from_dict(cls, description: dict) -> GridMapping:
        """Inverse of :meth:`to_dict`."""
        crop, network = description["crop"], description["network_camera"]
        return cls(
            raw=Camera.from_dict(description["raw_camera"]),
            undistorted=Camera.from_dict(description["undistorted_camera"]),
            crop=CropBox(int(crop["x0"]), int(crop["y0"]), int(crop["width"]), int(crop["height"])),
            network=Camera.from_dict(network),
        )


def write_grid(path: str | os.PathLike, grid: GridMapping) -> None:
    """Write ``grid.json`` atomically."""
    write_description(path, grid.to_dict())


def read_grid(path: str | os.PathLike) -> GridMapping:
    """Read a ``grid.json``; ``ValueError`` naming the file when it is missing or invalid."""
    description = read_description(path, GRID_SCHEMA, "rerun the sparse_data stage")
    return GridMapping.from_dict(description)
