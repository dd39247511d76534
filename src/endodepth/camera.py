"""The radial-tangential (Brown-Conrady, OpenCV order) endoscope camera model of the project,
and its one file format (``camera.json``).

A point in the camera frame ``(x, y, z)`` has normalised coordinates ``(x / z, y / z)``; the lens
moves them to distorted normalised coordinates (:func:`distort`, OpenCV's model with
``distortion = [k1, k2, p1, p2, k3]``), and ``K`` maps those to pixels in the OpenCV convention
(centre of the top-left pixel at (0, 0)). The endoscope sees only a circle of the sensor, the
field of view (``fov_centre``, ``fov_radius`` in pixels); outside it the image is black.

Every camera file of the pipeline (``truth/camera.json``, the calibrate stage's
``calibration.json``, ``undistorted/camera.json``, ``sparse/camera.json`` and the cameras of
``sparse/grid.json``) holds :meth:`Camera.to_dict`, checked against :data:`CAMERA_SCHEMA` when
read (docs/data-formats.md); :func:`read_camera` and :func:`write_camera` are the file pair. A user's known intrinsics
enter through one other format, the intrinsics file (:data:`INTRINSICS_SCHEMA`,
:func:`read_intrinsics`), and images resized to a processing resolution get their camera from
:func:`scaled_camera`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import yaml

from endodepth.atomic import atomic_path
from endodepth.geometry import pixel_grid

__all__ = [
    "CAMERA_SCHEMA",
    "INTRINSICS_SCHEMA",
    "Camera",
    "check_description",
    "read_description",
    "read_intrinsics",
    "scaled_camera",
    "distort",
    "fov_mask",
    "pixel_rays",
    "project_points",
    "read_camera",
    "undistort",
    "undistort_pixels",
    "undistortion_maps",
    "write_camera",
    "write_description",
]

MODEL = "OPENCV radial-tangential"
PIXEL_CONVENTION = "OpenCV: centre of the top-left pixel at (0, 0)"
DISTORTION_ORDER = ["k1", "k2", "p1", "p2", "k3"]

_POSITIVE = {"type": "number", "exclusiveMinimum": 0}
CAMERA_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "camera file (camera.json, endodepth.camera.Camera)",
    "type": "object",
    "required": ["width", "height", "K", "distortion"],
    "properties": {
        "model": {"const": MODEL},
        "pixel_convention": {"const": PIXEL_CONVENTION},
        "width": {"type": "integer", "minimum": 1, "description": "image width, pixels"},
        "height": {"type": "integer", "minimum": 1, "description": "image height, pixels"},
        "K": {
            "type": "object",
            "description": "pinhole intrinsics, pixels",
            "required": ["fx", "fy", "cx", "cy"],
            "properties": {
                "fx": _POSITIVE,
                "fy": _POSITIVE,
                "cx": {"type": "number"},
                "cy": {"type": "number"},
            },
        },
        "distortion": {
            "type": "array",
            "description": "[k1, k2, p1, p2, k3]; all 0 for a pinhole (undistorted) camera",
            "items": {"type": "number"},
            "minItems": 5,
            "maxItems": 5,
        },
        "distortion_order": {"const": DISTORTION_ORDER},
        "fov": {
            "type": "object",
            "description": "circular field of view, pixels; absent where unknown (no limit)",
            "required": ["cu", "cv", "radius"],
            "properties": {"cu": {"type": "number"}, "cv": {"type": "number"}, "radius": _POSITIVE},
        },
    },
}


_NON_NEGATIVE = {"type": "number", "minimum": 0}
INTRINSICS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "intrinsics file",
    "type": "object",
    "required": ["width", "height", "fx", "fy", "cx", "cy", "distortion"],
    "additionalProperties": False,
    "properties": {
        "width": {"type": "integer", "minimum": 1, "description": "image width, pixels"},
        "height": {"type": "integer", "minimum": 1, "description": "image height, pixels"},
        "fx": _POSITIVE,
        "fy": _POSITIVE,
        "cx": _NON_NEGATIVE,
        "cy": _NON_NEGATIVE,
        "distortion": {
            "type": "array",
            "description": "[k1, k2, p1, p2] or [k1, k2, p1, p2, k3]; all 0: already undistorted",
            "items": {"type": "number"},
            "minItems": 4,
            "maxItems": 5,
        },
    },
}


@dataclass(frozen=True)
class Camera:
    """Intrinsics ``fx, fy, cx, cy`` (pixels), ``distortion`` [k1, k2, p1, p2, k3], image size
    and the circular field of view (centre (u, v) and radius, pixels; infinite where unknown)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    fov_centre: tuple[float, float] = field(default=(0.0, 0.0))
    fov_radius: float = np.inf

    @classmethod
    def pinhole(cls, K: np.ndarray, width: int, height: int) -> Camera:
        """The distortion-free camera of ``K: (3, 3)`` and an image size."""
        return cls(
            width=int(width),
            height=int(height),
            fx=float(K[0, 0]),
            fy=float(K[1, 1]),
            cx=float(K[0, 2]),
            cy=float(K[1, 2]),
        )

    @property
    def K(self) -> np.ndarray:
        """Pinhole matrix ``(3, 3)``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        """JSON-ready description, the ``camera.json`` format (:data:`CAMERA_SCHEMA`); ``fov``
        only where the field of view is known."""
        description = {
            "model": MODEL,
            "pixel_convention": PIXEL_CONVENTION,
            "width": int(self.width),
            "height": int(self.height),
            "K": {
                "fx": float(self.fx),
                "fy": float(self.fy),
                "cx": float(self.cx),
                "cy": float(self.cy),
            },
            "distortion": [float(d) for d in self.distortion],
            "distortion_order": DISTORTION_ORDER,
        }
        if np.isfinite(self.fov_radius):
            fov = {"cu": self.fov_centre[0], "cv": self.fov_centre[1], "radius": self.fov_radius}
            description["fov"] = {key: float(value) for key, value in fov.items()}
        return description

    @classmethod
    def from_dict(cls, description: dict) -> Camera:
        """Inverse of :meth:`to_dict` (check the description with :func:`read_description`)."""
        k = description["K"]
        fov = description.get("fov", {"cu": 0.0, "cv": 0.0, "radius": np.inf})
        return cls(
            width=int(description["width"]),
            height=int(description["height"]),
            fx=float(k["fx"]),
            fy=float(k["fy"]),
            cx=float(k["cx"]),
            cy=float(k["cy"]),
            distortion=tuple(float(d) for d in description["distortion"]),
            fov_centre=(float(fov["cu"]), float(fov["cv"])),
            fov_radius=float(fov["radius"]),
        )


def read_description(path: str | os.PathLike, schema: dict, remedy: str) -> dict:
    """The JSON file at ``path`` if it satisfies ``schema``, else ``ValueError`` naming the file,
    the offending key and ``remedy`` (what the user should do)."""
    try:
        description = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise ValueError(
            f"{path} is not a readable {schema['title']} ({error}); {remedy}"
        ) from error
    return check_description(description, schema, path, remedy)


def check_description(description: object, schema: dict, path: str | os.PathLike, remedy: str):
    """``description`` (read from ``path``) if it satisfies ``schema`` and holds no NaN or
    infinite number, else ``ValueError`` naming the file, the offending key and ``remedy``."""
    try:
        jsonschema.validate(description, schema)
    except jsonschema.ValidationError as error:
        where = "/".join(str(key) for key in error.absolute_path) or "top level"
        message = f"{path} is not a valid {schema['title']}: {where}: {error.message}; {remedy}"
        raise ValueError(message) from None
    for where, value in _numbers(description):
        if not math.isfinite(value):
            raise ValueError(
                f"{path} is not a valid {schema['title']}: {where}: {value} is not a finite "
                f"number; {remedy}"
            )
    return description


def _numbers(value: object, where: str = "") -> Iterator[tuple[str, float]]:
    """``(key path, number)`` of every float in a JSON-like ``value`` (JSON's ``NaN`` and
    ``Infinity``, YAML's ``.nan`` and ``.inf`` pass a schema's ``number``)."""
    if isinstance(value, float):
        yield where or "top level", value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _numbers(item, f"{where}/{key}" if where else str(key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _numbers(item, f"{where}/{index}" if where else str(index))


def write_description(path: str | os.PathLike, description: dict) -> None:
    """Write a JSON description atomically (indented, sorted keys, final newline)."""
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(description, indent=2, sort_keys=True) + "\n")


def write_camera(path: str | os.PathLike, camera: Camera) -> None:
    """Write ``camera.json`` (:meth:`Camera.to_dict`) atomically."""
    write_description(path, camera.to_dict())


def read_camera(path: str | os.PathLike) -> Camera:
    """Read a ``camera.json``; ``ValueError`` naming the file when it is missing or invalid."""
    remedy = "rerun the stage that wrote it, or fix the file (docs/data-formats.md)"
    return Camera.from_dict(read_description(path, CAMERA_SCHEMA, remedy))


def read_intrinsics(path: str | os.PathLike) -> Camera:
    """The camera of a known-intrinsics file (YAML, or JSON for a ``.json`` name;
    :data:`INTRINSICS_SCHEMA`, docs/data-formats.md); ``ValueError`` naming the file and the
    missing or wrong value."""
    remedy = (
        "give width, height, fx, fy, cx, cy and distortion [k1, k2, p1, p2(, k3)] "
        "(docs/data-formats.md, intrinsics file)"
    )
    try:
        text = Path(path).read_text()
        description = json.loads(text) if Path(path).suffix == ".json" else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as error:
        raise ValueError(f"{path} is not a readable intrinsics file ({error}); {remedy}") from None
    check_description(description, INTRINSICS_SCHEMA, path, remedy)
    for centre, size in [("cx", "width"), ("cy", "height")]:
        if description[centre] > description[size] - 1:
            raise ValueError(
                f"{path} is not a valid intrinsics file: {centre} = {description[centre]} lies "
                f"outside the image ({size} {description[size]}); {remedy}"
            )
    distortion = [float(d) for d in description["distortion"]]
    return Camera(
        width=int(description["width"]),
        height=int(description["height"]),
        fx=float(description["fx"]),
        fy=float(description["fy"]),
        cx=float(description["cx"]),
        cy=float(description["cy"]),
        distortion=tuple(distortion + [0.0] * (5 - len(distortion))),
    )


def scaled_camera(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` for its images resized to ``width x height`` (``cv2.resize``).

    The OpenCV pixel convention makes a resize by ``s`` map ``u`` to ``(u + 0.5) s - 0.5``, so
    with ``s_u = width / camera.width`` and ``s_v = height / camera.height``:
    ``fx' = fx s_u``, ``cx' = (cx + 0.5) s_u - 0.5`` (and ``fy, cy`` with ``s_v``); the
    distortion acts on normalised coordinates and is unchanged; the field of view scales alike.
    """
    s_u, s_v = width / camera.width, height / camera.height
    cu, cv = camera.fov_centre
    return Camera(
        width=int(width),
        height=int(height),
        fx=camera.fx * s_u,
        fy=camera.fy * s_v,
        cx=(camera.cx + 0.5) * s_u - 0.5,
        cy=(camera.cy + 0.5) * s_v - 0.5,
        distortion=camera.distortion,
        fov_centre=((cu + 0.5) * s_u - 0.5, (cv + 0.5) * s_v - 0.5),
        fov_radius=camera.fov_radius * s_u,
    )


def distort(xy: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Radial-tangential distortion of normalised coordinates ``xy: (..., 2)`` -> ``(..., 2)``.

    OpenCV's model: ``x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
    ``y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y``.
    """
    k1, k2, p1, p2, k3 = np.asarray(distortion, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def _distortion_jacobian(xy: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Jacobian ``(..., 2, 2)`` of :func:`distort` at ``xy: (..., 2)``."""
    k1, k2, p1, p2, k3 = np.asarray(distortion, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    jacobian = np.empty(xy.shape[:-1] + (2, 2))
    jacobian[..., 0, 0] = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
    jacobian[..., 0, 1] = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
    jacobian[..., 1, 0] = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
    jacobian[..., 1, 1] = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
    return jacobian


def undistort(
    xy_distorted: np.ndarray, distortion: np.ndarray, iterations: int = 20, tolerance: float = 1e-13
) -> np.ndarray:
    """Inverse of :func:`distort` by Newton's method: ``xy_distorted: (..., 2)`` -> ``(..., 2)``.

    Converges to machine precision wherever the distortion is invertible (the field of view of
    a sensible lens); starts from the distorted coordinates themselves and stops after
    ``iterations`` steps or when the largest residual is below ``tolerance``.
    """
    target = np.asarray(xy_distorted, dtype=np.float64)
    xy = target.copy()
    for _ in range(iterations):
        residual = distort(xy, distortion) - target
        if np.abs(residual).max(initial=0.0) < tolerance:
            break
        j = _distortion_jacobian(xy, distortion)
        determinant = j[..., 0, 0] * j[..., 1, 1] - j[..., 0, 1] * j[..., 1, 0]
        xy[..., 0] -= (
            j[..., 1, 1] * residual[..., 0] - j[..., 0, 1] * residual[..., 1]
        ) / determinant
        xy[..., 1] -= (
            j[..., 0, 0] * residual[..., 1] - j[..., 1, 0] * residual[..., 0]
        ) / determinant
    return xy


def project_points(points_cam: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Project ``points_cam: (N, 3)`` (camera frame) through the distorted camera.

    Returns pixels ``uv: (N, 2)`` (OpenCV convention) and depths ``z: (N,)``; points with
    ``z <= 0`` get non-finite pixels.
    """
    z = points_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        normalised = points_cam[:, :2] / z[:, None]
    distorted = distort(normalised, np.asarray(camera.distortion))
    uv = distorted * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    return uv, z


def undistort_pixels(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """Undistorted normalised coordinates ``(..., 2)`` of raw pixels ``uv: (..., 2)``."""
    distorted = (np.asarray(uv, dtype=np.float64) - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    return undistort(distorted, np.asarray(camera.distortion))


def pixel_rays(camera: Camera, supersampling: int = 1) -> np.ndarray:
    """Camera-frame rays ``(H * s, W * s, 3)`` with ``z = 1`` through the raw (distorted) pixels.

    A ray scaled by a z-depth gives the camera-frame point seen at that pixel. With
    ``supersampling = s`` each pixel holds an s x s grid of sub-pixel rays (row-major, the
    sub-pixel centres at offsets ``(i + 0.5) / s - 0.5``).
    """
    s = supersampling
    uv = (pixel_grid(camera.height * s, camera.width * s) + 0.5) / s - 0.5
    normalised = undistort_pixels(uv, camera)
    return np.concatenate([normalised, np.ones(normalised.shape[:-1] + (1,))], axis=-1)


def fov_mask(camera: Camera) -> np.ndarray:
    """Boolean ``(H, W)`` mask of the pixels inside the circular field of view."""
    uv = pixel_grid(camera.height, camera.width)
    distance = np.linalg.norm(uv - np.asarray(camera.fov_centre), axis=-1)
    return distance <= camera.fov_radius


def undistortion_maps(raw: Camera, pinhole: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps ``(pinhole.height, pinhole.width)`` float32 from the image of the
    distortion-free ``pinhole`` camera to the raw image of ``raw``
    (``cv2.initUndistortRectifyMap``); the one way the project builds undistortion maps."""
    return cv2.initUndistortRectifyMap(
        raw.K,
        np.asarray(raw.distortion, dtype=np.float64),
        None,
        pinhole.K,
        (pinhole.width, pinhole.height),
        cv2.CV_32FC1,
    )
