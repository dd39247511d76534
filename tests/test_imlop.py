"""IMLOP similarity registration against known transforms, Open3D ICP and brute force."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from endodepth.evaluation.ct import oriented_cloud, sample_uniform
from endodepth.evaluation.imlop import (
    ImlopOptions,
    Similarity,
    Surface,
    best_rotation_in_cap,
    closest_point_on_triangle,
    register,
)
from endodepth.geometry import invert, rotation_angle_deg
from endodepth.synthetic.cavity_scene import (
    K,
    camera_from_world,
    cavity_mesh,
    random_similarity_offset,
    render_depth,
)


@pytest.fixture(scope="module")
def scene():
    """Cavity surface, 3000 oriented points of one rendered view, the true similarity."""
    mesh = cavity_mesh(6)
    cam_from_world = camera_from_world()
    points, normals, _ = oriented_cloud(render_depth(mesh, cam_from_world), K)
    chosen = sample_uniform(len(points), 3000, seed=0)
    world_from_cam = invert(cam_from_world)
    truth = Similarity(1.0, world_from_cam[:3, :3], world_from_cam[:3, 3])
    return Surface(mesh.vertices, mesh.faces), points[chosen], normals[chosen], truth, mesh


def perturbed(truth: Similarity, points: np.ndarray, angle, shift, scale_change, seed):
    """``truth`` followed by a rotation, shift and scaling about the registered centroid."""
    rotation, translation, scale = random_similarity_offset(
        np.random.default_rng(seed), angle, shift, scale_change
    )
    centre = truth.apply(points).mean(axis=0)
    return Similarity(
        scale * truth.scale,
        rotation @ truth.rotation,
        scale * rotation @ (truth.translation - centre) + centre + translation,
    )


def errors(estimate: Similarity, truth: Similarity, points: np.ndarray) -> tuple[float, ...]:
    """Rotation error (deg), relative scale error, mean TRE (mm) over ``points``."""
    tre = np.linalg.norm(estimate.apply(points) - truth.apply(points), axis=1).mean()
    angle = rotation_angle_deg(estimate.rotation @ truth.rotation.T)
    return angle, abs(estimate.scale / truth.scale - 1), float(tre)


def with_outliers(points, normals, fraction, seed):
    """Push ``fraction`` of the points 10-25 % along their rays and give them random normals."""
    rng = np.random.default_rng(seed)
    points, normals = points.copy(), normals.copy()
    bad = rng.choice(len(points), int(fraction * len(points)), replace=False)
    points[bad] *= 1 + rng.uniform(0.10, 0.25, (len(bad), 1))
    random = rng.normal(size=(len(bad), 3))
    normals[bad] = random / np.linalg.norm(random, axis=1, keepdims=True)
    return points, normals, np.setdiff1d(np.arange(len(points)), bad)


def test_closest_point_on_triangle_matches_open3d():
    rng = np.random.default_rng(0)
    corners = rng.normal(size=(300, 3, 3))
    queries = rng.normal(size=(300, 3)) * 2
    ours = closest_point_on_triangle(queries, corners[:, 0], corners[:, 1], corners[:, 2])
    for query, triangle, point in zip(queries, corners, ours, strict=True):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(triangle.astype(np.float32)),
            o3d.core.Tensor(np.array([[0, 1, 2]], dtype=np.uint32)),
        )
        reference = scene.compute_closest_points(o3d.core.Tensor(query[None].astype(np.float32)))
        assert np.allclose(point, reference["points"].numpy()[0], atol=1e-5)


@pytest.mark.parametrize("theta_max_deg", [5.0, 20.0, 60.0, 180.0])
def test_best_rotation_in_cap_beats_every_sampled_rotation_of_the_cap(theta_max_deg):
    rng = np.random.default_rng(1)
    h = rng.normal(size=(3, 3)) * 3
    rotation0 = Rotation.random(random_state=2).as_matrix()
    best = best_rotation_in_cap(h, rotation0, theta_max_deg)
    axes = rng.normal(size=(100_000, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(theta_max_deg) * rng.uniform(0, 1, (100_000, 1)) ** (1 / 3)
    samples = Rotation.from_rotvec(axes * angles).as_matrix() @ rotation0
    sampled = np.einsum("nij,ij->n", samples, h)
    assert rotation_angle_deg(best @ rotation0.T) <= theta_max_deg + 1e-6
    assert np.trace(best.T @ h) >= sampled.max() - 1e-9


def test_oriented_match_is_the_brute_force_minimum_when_every_triangle_is_searched():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    surface = Surface(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 3)) * 6
    normals = rng.normal(size=(200, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    sigma2, kappa = 4.0, 3.0
    matches, ids = surface.oriented_match(points, normals, sigma2, kappa, len(mesh.faces))
    corners = mesh.vertices[mesh.faces]
    for point, normal, match, triangle in zip(points, normals, matches, ids, strict=True):
        closest = closest_point_on_triangle(
            np.broadcast_to(point, (len(corners), 3)), corners[:, 0], corners[:, 1], corners[:, 2]
        )
        cost = kappa * (1 - mesh.face_normals @ normal)
        cost += np.sum((closest - point) ** 2, axis=1) / (2 * sigma2)
        assert cost[triangle] == pytest.approx(cost.min(), abs=1e-9)
        assert np.allclose(match, closest[triangle])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_known_similarity_from_10_degrees_3_mm_10_percent(scene, seed):
    surface, points, normals, truth, _ = scene
    scale_change = 0.1 if seed % 2 == 0 else -0.1
    initial = perturbed(truth, points, 10.0, 3.0, scale_change, seed)
    assert errors(initial, truth, points)[2] > 3.0
    result = register(points, normals, surface, initial)
    angle, scale, tre = errors(result.similarity, truth, points)
    assert result.converged and not result.bound_active
    assert angle < 0.5 and scale < 0.01 and tre < 0.1


def test_the_stopping_rule_is_relative_to_the_match_noise(scene):
    """With 1 % depth noise (sigma ~0.1 mm) the default stops well before a rule of 1e-6 sigma,
    at the same accuracy."""
    surface, points, normals, truth, _ = scene
    noisy = points * (1 + np.random.default_rng(8).normal(0, 0.01, (len(points), 1)))
    initial = perturbed(truth, points, 10.0, 3.0, 0.1, seed=9)
    default = register(noisy, normals, surface, initial)
    strict = register(noisy, normals, surface, initial, ImlopOptions(displacement_tol=1e-6))
    assert default.converged and default.iterations < 0.8 * strict.iterations
    default_tre, strict_tre = (errors(r.similarity, truth, points)[2] for r in (default, strict))
    assert default_tre < 0.05 and abs(default_tre - strict_tre) < 0.005


def test_beats_open3d_icp_with_scaling_under_20_percent_gross_outliers(scene):
    surface, points, normals, truth, mesh = scene
    points, normals, clean = with_outliers(points, normals, 0.2, seed=4)
    initial = perturbed(truth, points, 10.0, 3.0, 0.1, seed=5)
    ours = register(points, normals, surface, initial)
    icp = o3d.pipelines.registration.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)),
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(mesh.vertices)),
        3.0,
        initial.matrix(),
        o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True),
        o3d.pipelines.registration.ICPConvergenceCriteria(1e-9, 1e-9, 200),
    )
    ours_angle, ours_scale, ours_tre = errors(ours.similarity, truth, points[clean])
    icp_angle, icp_scale, icp_tre = errors(
        Similarity.from_matrix(icp.transformation), truth, points[clean]
    )
    assert ours_angle < 0.5 and ours_scale < 0.01 and ours_tre < 0.1
    assert ours_tre < icp_tre / 5 and ours_angle < icp_angle / 5 and ours_scale < icp_scale / 5
    assert 0.75 < ours.inlier_fraction < 0.85


def test_a_start_beyond_theta_max_ends_on_the_rotation_bound(scene):
    surface, points, normals, truth, _ = scene
    initial = perturbed(truth, points, 25.0, 0.0, 0.0, seed=6)
    result = register(points, normals, surface, initial, ImlopOptions(theta_max_deg=15.0))
    offset = rotation_angle_deg(result.rotation @ initial.rotation.T)
    assert offset <= 15.0 + 1e-6
    assert offset == pytest.approx(15.0, abs=1e-3) and result.rotation_bound_active


def test_scale_and_translation_stay_inside_their_bounds(scene):
    surface, points, normals, truth, _ = scene
    initial = perturbed(truth, points, 0.0, 8.0, 0.4, seed=7)
    options = ImlopOptions(scale_bound=0.1, translation_bound_mm=2.0, max_iterations=30)
    result = register(points, normals, surface, initial, options)
    centre = points.mean(axis=0)
    moved = np.linalg.norm(result.similarity.apply(centre[None]) - initial.apply(centre[None]))
    assert 0.9 - 1e-9 <= result.scale / initial.scale <= 1.1 + 1e-9
    assert moved <= 2.0 + 1e-9
    assert result.scale_bound_active and result.translation_bound_active


def test_first_minimum_per_run_matches_a_sort_per_key():
    """The candidate search keeps, per point (a run of equal keys), the first lowest cost."""
    from endodepth.evaluation.imlop import _first_minimum_per_run

    rng = np.random.default_rng(3)
    keys = np.sort(rng.integers(0, 50, 400))
    values = rng.integers(0, 5, 400).astype(float)  # many ties
    values[rng.random(400) < 0.1] = np.nan
    values[keys == keys[0]] = np.nan  # a run of NaN only
    expected = []
    for key in np.unique(keys):
        indices = np.flatnonzero(keys == key)
        finite = indices[~np.isnan(values[indices])]
        expected.append(finite[np.argmin(values[finite])] if len(finite) else indices[0])
    np.testing.assert_array_equal(_first_minimum_per_run(keys, values), expected)
