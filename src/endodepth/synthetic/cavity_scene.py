"""Check scene: a bumpy closed cavity (mm) seen by a pinhole camera inside it.

Shared by tests/test_imlop.py, tests/test_ct_evaluation.py and bench/experiments/imlop.py. Independent
of the synthetic anatomy generator on purpose. Depth is rendered with Open3D ray casting
(:func:`endodepth.synthetic.render.pinhole_depth`).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from endodepth.geometry import invert, make_pose
from endodepth.synthetic.render import make_scene, pinhole_depth

__all__ = [
    "HEIGHT",
    "K",
    "WIDTH",
    "camera_from_world",
    "cavity_mesh",
    "random_similarity_offset",
    "render_depth",
]

HEIGHT, WIDTH = 128, 160
K = np.array([[80.0, 0.0, 79.5], [0.0, 80.0, 63.5], [0.0, 0.0, 1.0]])


def cavity_mesh(subdivisions: int = 6) -> trimesh.Trimesh:
    """Deformed ellipsoid (semi-axes 30, 20, 16 mm) with smooth bumps; normals point inward.

    ``subdivisions=6`` gives 81,920 triangles, ``7`` gives 327,680.
    """
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    directions = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    x, y, z = directions.T
    ellipsoid = 1.0 / np.sqrt((x / 30.0) ** 2 + (y / 20.0) ** 2 + (z / 16.0) ** 2)
    bumps = 1.0 + 0.07 * np.sin(5 * x + 1.0) * np.sin(4 * y) + 0.05 * np.cos(7 * z + 2 * x)
    bumps += 0.03 * np.sin(11 * y + 3 * z)
    vertices = directions * (ellipsoid * bumps)[:, None]
    return trimesh.Trimesh(vertices, sphere.faces[:, ::-1], process=False)


def camera_from_world() -> np.ndarray:
    """A camera inside the cavity at (-8, 2, 1) mm looking toward +x and slightly down."""
    world_from_cam_rotation = Rotation.from_euler("yxz", [90.0, -10.0, 5.0], degrees=True)
    return invert(make_pose(world_from_cam_rotation.as_matrix(), np.array([-8.0, 2.0, 1.0])))


def render_depth(mesh: trimesh.Trimesh, cam_from_world: np.ndarray) -> np.ndarray:
    """z-depth ``(HEIGHT, WIDTH)`` of ``mesh`` seen with ``K`` (inf where no surface is hit)."""
    scene = make_scene(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    return pinhole_depth(scene, K, cam_from_world, HEIGHT, WIDTH)


def random_similarity_offset(
    rng: np.random.Generator, angle_deg: float, shift_mm: float, scale_change: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Rotation of exactly ``angle_deg`` about a random axis, a shift of ``shift_mm``, a scale."""
    axis = rng.normal(size=3)
    shift = rng.normal(size=3)
    rotation = Rotation.from_rotvec(np.radians(angle_deg) * axis / np.linalg.norm(axis))
    return rotation.as_matrix(), shift_mm * shift / np.linalg.norm(shift), 1.0 + scale_change
