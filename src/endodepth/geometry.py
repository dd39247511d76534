"""Rigid and similarity geometry shared by the renderer, the data stages, training and evaluation.

Conventions (see docs/data-formats.md):

- A pose is a 4x4 float64 matrix named by the frames it maps, ``cam_from_world`` (world-to-camera,
  as COLMAP stores it) or ``T_k_from_j``; ``p_cam = cam_from_world @ p_world``.
- Pixels follow OpenCV: the centre of the top-left pixel is (0, 0), u grows right, v down.
- Depth is z-depth, the third coordinate of a point in the camera frame.
- Quaternions are (w, x, y, z), unit norm, as in COLMAP.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "backproject",
    "invert",
    "make_pose",
    "matrix_from_quaternion",
    "pixel_grid",
    "project",
    "quaternion_from_matrix",
    "relative_pose",
    "rotation_angle_deg",
    "transform",
    "umeyama",
]


def make_pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Stack ``rotation: (3, 3)`` and ``translation: (3,)`` into a 4x4 pose."""
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(translation).reshape(3)
    return pose


def invert(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid ``pose: (..., 4, 4)``, e.g. ``world_from_cam = invert(cam_from_world)``."""
    rotation_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    inverse = np.zeros_like(pose)
    inverse[..., :3, :3] = rotation_t
    inverse[..., :3, 3] = -(rotation_t @ pose[..., :3, 3:4])[..., 0]
    inverse[..., 3, 3] = 1.0
    return inverse


def relative_pose(cam_j_from_world: np.ndarray, cam_k_from_world: np.ndarray) -> np.ndarray:
    """``T_k_from_j`` mapping points in camera j to camera k (paper: T^k_j)."""
    return cam_k_from_world @ invert(cam_j_from_world)


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply ``pose: (4, 4)`` to ``points: (..., 3)``; returns ``(..., 3)``."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection (paper eq. 2) of ``points_cam: (N, 3)`` with ``K: (3, 3)``.

    Returns pixel coordinates ``uv: (N, 2)`` and depths ``z: (N,)``.
    Points with ``z <= 0`` get non-finite coordinates; filter them with ``z``.
    """
    z = points_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        normalised = points_cam[:, :2] / z[:, None]
    uv = normalised @ K[:2, :2].T + K[:2, 2]
    return uv, z


def pixel_grid(height: int, width: int) -> np.ndarray:
    """Pixel centres ``(H, W, 2)`` as (u, v), in the OpenCV convention."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(H, W, 3)`` of every pixel of a z-depth map ``depth: (H, W)``."""
    uv = pixel_grid(*depth.shape)
    rays = np.concatenate([uv, np.ones(depth.shape + (1,))], axis=-1) @ np.linalg.inv(K).T
    return rays * depth[..., None]


def matrix_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` from a quaternion (w, x, y, z); normalises ``q`` first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) with ``w >= 0`` of a rotation matrix ``(3, 3)``.

    Takes the eigenvector of the largest eigenvalue of Bar-Itzhack's symmetric 4x4 matrix,
    which is stable for every rotation angle.
    """
    r = rotation
    k = (
        np.array(
            [
                [
                    r[0, 0] - r[1, 1] - r[2, 2],
                    r[1, 0] + r[0, 1],
                    r[2, 0] + r[0, 2],
                    r[2, 1] - r[1, 2],
                ],
                [
                    r[1, 0] + r[0, 1],
                    r[1, 1] - r[0, 0] - r[2, 2],
                    r[2, 1] + r[1, 2],
                    r[0, 2] - r[2, 0],
                ],
                [
                    r[2, 0] + r[0, 2],
                    r[2, 1] + r[1, 2],
                    r[2, 2] - r[0, 0] - r[1, 1],
                    r[1, 0] - r[0, 1],
                ],
                [
                    r[2, 1] - r[1, 2],
                    r[0, 2] - r[2, 0],
                    r[1, 0] - r[0, 1],
                    r[0, 0] + r[1, 1] + r[2, 2],
                ],
            ]
        )
        / 3.0
    )
    _, vectors = np.linalg.eigh(k)
    x, y, z, w = vectors[:, -1]
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (0 for the identity)."""
    cos = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)))


def umeyama(
    source: np.ndarray, target: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``target ~ s R source + t`` (Umeyama, PAMI 1991).

    ``source, target: (N, 3)`` corresponding points, ``N >= 3`` not collinear.
    Returns ``(s, R: (3, 3), t: (3,))``; ``s = 1`` when ``with_scale`` is false.
    """
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"umeyama needs two (N, 3) arrays, got {source.shape} and {target.shape}")
    mean_source, mean_target = source.mean(axis=0), target.mean(axis=0)
    centred_source, centred_target = source - mean_source, target - mean_target
    covariance = centred_target.T @ centred_source / len(source)
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.eye(3)
    sign[2, 2] = np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0
    rotation = u @ sign @ vt
    variance = (centred_source**2).sum() / len(source)
    scale = float(np.trace(np.diag(singular) @ sign) / variance) if with_scale else 1.0
    translation = mean_target - scale * rotation @ mean_source
    return scale, rotation, translation
