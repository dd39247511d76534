"""Shared geometry against independent references (OpenCV, SciPy)."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from endodepth.geometry import (
    backproject,
    invert,
    make_pose,
    matrix_from_quaternion,
    project,
    quaternion_from_matrix,
    relative_pose,
    rotation_angle_deg,
    transform,
    umeyama,
)

K = np.array([[210.0, 0.0, 161.3], [0.0, 205.0, 119.7], [0.0, 0.0, 1.0]])


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return make_pose(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3) * 5)


def test_project_matches_opencv():
    rng = np.random.default_rng(0)
    cam_from_world = random_pose(rng)
    world = transform(invert(cam_from_world), rng.uniform([-5, -5, 5], [5, 5, 40], (50, 3)))
    rvec, _ = cv2.Rodrigues(cam_from_world[:3, :3])
    expected, _ = cv2.projectPoints(world, rvec, cam_from_world[:3, 3], K, None)
    uv, z = project(transform(cam_from_world, world), K)
    np.testing.assert_allclose(uv, expected[:, 0], atol=1e-9)
    assert np.all(z > 0)


def test_backproject_inverts_project():
    depth = np.random.default_rng(1).uniform(2, 30, (24, 32))
    points = backproject(depth, K)
    uv, z = project(points.reshape(-1, 3), K)
    v, u = np.mgrid[0:24, 0:32]
    np.testing.assert_allclose(uv, np.stack([u.ravel(), v.ravel()], 1), atol=1e-9)
    np.testing.assert_allclose(z, depth.ravel())


@pytest.mark.parametrize("seed", range(5))
def test_quaternions_match_scipy(seed):
    rotation = Rotation.random(random_state=seed)
    expected = rotation.as_quat(scalar_first=True)
    expected = expected if expected[0] >= 0 else -expected
    np.testing.assert_allclose(quaternion_from_matrix(rotation.as_matrix()), expected, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion(expected), rotation.as_matrix(), atol=1e-12)


def test_relative_pose_and_inverse():
    rng = np.random.default_rng(2)
    cam_j, cam_k = random_pose(rng), random_pose(rng)
    world = rng.normal(size=(10, 3))
    T_k_from_j = relative_pose(cam_j, cam_k)
    np.testing.assert_allclose(
        transform(T_k_from_j, transform(cam_j, world)), transform(cam_k, world), atol=1e-12
    )
    np.testing.assert_allclose(invert(cam_j) @ cam_j, np.eye(4), atol=1e-12)
    assert rotation_angle_deg(np.eye(3)) == 0.0
    angle = rotation_angle_deg(Rotation.from_rotvec([0, 0, np.radians(33)]).as_matrix())
    assert angle == pytest.approx(33.0)


def test_umeyama_recovers_similarity():
    rng = np.random.default_rng(3)
    source = rng.normal(size=(40, 3)) * 10
    rotation = Rotation.random(random_state=rng).as_matrix()
    target = 1.7 * source @ rotation.T + np.array([3.0, -2.0, 8.0])
    scale, r, t = umeyama(source, target)
    assert scale == pytest.approx(1.7)
    np.testing.assert_allclose(r, rotation, atol=1e-10)
    np.testing.assert_allclose(t, [3.0, -2.0, 8.0], atol=1e-9)
    _, r_rigid, _ = umeyama(source, source @ rotation.T, with_scale=False)
    np.testing.assert_allclose(r_rigid, rotation, atol=1e-10)
