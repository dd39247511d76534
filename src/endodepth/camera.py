"""The radial-tangential (Brown-Conrady, OpenCV order) endoscope camera model of the project.

A point in the camera frame ``(x, y, z)`` has normalised coordinates ``(x / z, y / z)``; the lens
moves them to distorted normalised coordinates (:func:`distort`, OpenCV's model with
``distortion = [k1, k2, p1, p2, k3]``), and ``K`` maps those to pixels in the OpenCV convention
(centre of the top-left pixel at (0, 0)). The endoscope sees only a circle of the sensor, the
field of view (``fov_centre``, ``fov_radius`` in pixels); outside it the image is black.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from endodepth.geometry import pixel_grid

__all__ = [
    "Camera",
    "distort",
    "fov_mask",
    "lens_description",
    "pixel_rays",
    "project_points",
    "undistort",
    "undistort_pixels",
    "undistortion_map",
]


@dataclass(frozen=True)
class Camera:
    """Intrinsics ``fx, fy, cx, cy`` (pixels), ``distortion`` [k1, k2, p1, p2, k3], image size
    and the circular field of view (centre (u, v) and radius, pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    fov_centre: tuple[float, float] = field(default=(0.0, 0.0))
    fov_radius: float = np.inf

    @property
    def K(self) -> np.ndarray:
        """Pinhole matrix ``(3, 3)``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        """JSON-ready description (the ``truth/camera.json`` format, see docs/synthetic.md)."""
        fov = {"cu": self.fov_centre[0], "cv": self.fov_centre[1], "radius": self.fov_radius}
        return lens_description(self.width, self.height, self.K, self.distortion) | {"fov": fov}

    @classmethod
    def from_dict(cls, description: dict) -> Camera:
        """Inverse of :meth:`to_dict`."""
        k, fov = description["K"], description["fov"]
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


def lens_description(width: int, height: int, K: np.ndarray, distortion) -> dict:
    """The JSON description of an image size, ``K: (3, 3)`` and ``[k1, k2, p1, p2, k3]``
    shared by ``truth/camera.json`` and the calibrate stage's ``calibration.json``."""
    return {
        "model": "OPENCV radial-tangential",
        "pixel_convention": "OpenCV: centre of the top-left pixel at (0, 0)",
        "width": int(width),
        "height": int(height),
        "K": {
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
        },
        "distortion": [float(d) for d in distortion],
        "distortion_order": ["k1", "k2", "p1", "p2", "k3"],
    }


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


def undistortion_map(
    camera: Camera, K_new: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps ``(height, width)`` float32 from a pinhole image with ``K_new`` to the
    raw distorted image of ``camera`` (the same maps as ``cv2.initUndistortRectifyMap``)."""
    uv = pixel_grid(height, width)
    normalised = (uv - K_new[:2, 2]) / np.diag(K_new)[:2]
    points = np.concatenate([normalised, np.ones((height, width, 1))], axis=-1).reshape(-1, 3)
    raw, _ = project_points(points, camera)
    raw = raw.reshape(height, width, 2).astype(np.float32)
    return raw[..., 0], raw[..., 1]
