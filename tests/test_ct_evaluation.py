"""CT-based evaluation on a rendered view of a known cavity mesh."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pytest

from endodepth.evaluation.ct import (
    evaluate_frame,
    frame_summary,
    landmark_points,
    oriented_cloud,
    read_surface,
    robust_initial_alignment,
    sample_uniform,
    true_points,
    write_registered_clouds,
)
from endodepth.evaluation.fold import landmarks_in_frame
from endodepth.evaluation.imlop import Surface
from endodepth.geometry import backproject, invert, rotation_angle_deg, transform
from endodepth.synthetic.cavity_scene import (
    HEIGHT,
    WIDTH,
    K,
    camera_from_world,
    cavity_mesh,
    render_depth,
)

LANDMARK_PIXELS = np.array([[20, 15], [140, 20], [80, 64], [25, 110], [135, 105], [60, 40]])


@pytest.fixture(scope="module")
def view():
    mesh = cavity_mesh(6)
    cam_from_world = camera_from_world()
    depth = render_depth(mesh, cam_from_world)
    world_from_cam = invert(cam_from_world)
    landmarks_ct = transform(
        world_from_cam, backproject(depth, K)[LANDMARK_PIXELS[:, 1], LANDMARK_PIXELS[:, 0]]
    )
    return mesh, depth, world_from_cam, landmarks_ct


def test_plane_normals_are_the_plane_normal_facing_the_camera():
    normal, offset = np.array([0.2, -0.3, -1.0]) / np.linalg.norm([0.2, -0.3, -1.0]), -30.0
    rays = np.concatenate(
        [np.indices((HEIGHT, WIDTH))[::-1].transpose(1, 2, 0), np.ones((HEIGHT, WIDTH, 1))], -1
    )
    depth = offset / ((rays @ np.linalg.inv(K).T) @ normal)  # points X with normal . X = offset
    points, normals, pixels = oriented_cloud(depth, K)
    assert len(points) == (HEIGHT - 2) * (WIDTH - 2)
    assert np.allclose(points @ normal, offset)
    assert np.allclose(normals, normal)  # normal . X < 0 on the plane: it faces the camera
    assert np.allclose(
        points, backproject(depth, K)[pixels[:, 1].astype(int), pixels[:, 0].astype(int)]
    )


def test_landmark_depth_is_bilinear_at_fractional_pixels():
    v, u = np.indices((HEIGHT, WIDTH)).astype(float)
    depth = 10.0 + 0.1 * u + 0.2 * v
    pixels = np.array([[10.25, 7.5], [100.0, 60.75]])
    points = landmark_points(depth, K, pixels)
    z = 10.0 + 0.1 * pixels[:, 0] + 0.2 * pixels[:, 1]
    assert np.allclose(points[:, 2], z)
    assert np.allclose((points / points[:, 2:]) @ K.T, np.c_[pixels, np.ones(2)])


def test_landmark_without_depth_is_refused():
    depth = np.full((HEIGHT, WIDTH), 20.0)
    depth[10, 11] = np.nan
    with pytest.raises(ValueError, match="without valid depth"):
        landmark_points(depth, K, np.array([[10.5, 10.0]]))


def test_landmarks_give_the_known_similarity(view):
    _, depth, world_from_cam, landmarks_ct = view
    scale = 0.05  # the prediction is in other units
    cam = landmark_points(depth * scale, K, LANDMARK_PIXELS)
    surface = Surface(view[0].vertices, view[0].faces)
    points = oriented_cloud(depth * scale, K)[0][::7]
    initial = robust_initial_alignment(cam, landmarks_ct, surface, points).similarity
    assert initial.scale == pytest.approx(1 / scale, rel=1e-6)
    assert rotation_angle_deg(initial.rotation @ world_from_cam[:3, :3].T) < 1e-5
    assert np.allclose(initial.translation, world_from_cam[:3, 3], atol=1e-4)


def misplaced(landmarks_ct: np.ndarray, which: int, offset_mm: float) -> np.ndarray:
    """The landmarks with one CT point moved ``offset_mm`` (picked on the wrong tissue)."""
    moved = landmarks_ct.copy()
    moved[which] += offset_mm * np.array([0.6, 0.0, 0.8])
    return moved


@pytest.mark.parametrize("which", [0, 2, 5])
def test_one_bad_landmark_is_left_out_and_the_rest_give_the_true_pose(view, which):
    mesh, depth, world_from_cam, landmarks_ct = view
    surface = Surface(mesh.vertices, mesh.faces)
    points = oriented_cloud(depth, K)[0][::7]
    cam = landmark_points(depth, K, LANDMARK_PIXELS)
    bad = misplaced(landmarks_ct, which, 10.0)
    kept = robust_initial_alignment(cam, bad, surface, points, leave_one_out=False)
    alignment = robust_initial_alignment(cam, bad, surface, points)
    assert kept.left_out is None and kept.median_distance_mm > 0.5
    assert alignment.left_out == which and alignment.median_distance_all_mm > 0.5
    assert alignment.median_distance_mm < 1e-3
    assert rotation_angle_deg(alignment.similarity.rotation @ world_from_cam[:3, :3].T) < 1e-4
    assert np.allclose(alignment.similarity.translation, world_from_cam[:3, 3], atol=1e-3)


def test_good_landmarks_are_all_kept_and_three_cannot_spare_one(view):
    mesh, depth, _, landmarks_ct = view
    surface = Surface(mesh.vertices, mesh.faces)
    points = oriented_cloud(depth, K)[0][::7]
    cam = landmark_points(depth, K, LANDMARK_PIXELS)
    assert robust_initial_alignment(cam, landmarks_ct, surface, points).left_out is None
    three = robust_initial_alignment(cam[:3], misplaced(landmarks_ct, 0, 10.0)[:3], surface, points)
    assert three.left_out is None


def test_a_frame_with_one_bad_landmark_still_registers_to_the_true_pose(view):
    mesh, depth, world_from_cam, landmarks_ct = view
    surface = Surface(mesh.vertices, mesh.faces)
    bad = misplaced(landmarks_ct, 2, 10.0)
    result = evaluate_frame(
        depth, K, surface, LANDMARK_PIXELS, bad, n_points=1000, truth=(depth, world_from_cam)
    )
    assert result.alignment.left_out == 2 and frame_summary(result)["landmark_left_out"] == 1
    assert result.initial_tre_mm < 1e-2 and result.tre_mm < 0.05


def test_sample_uniform_is_seeded_and_without_repeats():
    first, second = sample_uniform(10_000, 3000, seed=4), sample_uniform(10_000, 3000, seed=4)
    assert np.array_equal(first, second) and len(np.unique(first)) == 3000
    with pytest.raises(ValueError, match="cannot sample"):
        sample_uniform(100, 3000, seed=0)


@pytest.mark.parametrize("scale", [1.0, 0.05])
def test_a_rendered_view_registers_back_with_zero_residual_and_the_true_pose(view, scale):
    mesh, depth, world_from_cam, landmarks_ct = view
    noisy = landmarks_ct + np.random.default_rng(0).normal(scale=0.5, size=landmarks_ct.shape)
    surface = Surface(mesh.vertices, mesh.faces)
    result = evaluate_frame(
        depth * scale, K, surface, LANDMARK_PIXELS, noisy, seed=1, truth=(depth, world_from_cam)
    )
    assert result.initial_residual_mm > 0.1
    assert result.residual_mm < 0.01 and result.tre_mm < 0.05
    # the landmark noise (0.5 mm) misplaces the initial alignment; IMLOP removes it
    assert result.initial_tre_mm > 0.1 and result.initial_tre_mm > 10 * result.tre_mm
    assert result.registration.scale == pytest.approx(1 / scale, rel=2e-3)
    assert rotation_angle_deg(result.registration.rotation @ world_from_cam[:3, :3].T) < 0.1
    assert not result.surface_flipped and len(result.registered) == 3000
    assert np.allclose(result.registered, result.registration.similarity.apply(result.points_cam))


def test_an_outward_oriented_surface_is_flipped_and_still_registers(view):
    mesh, depth, world_from_cam, landmarks_ct = view
    outward = Surface(mesh.vertices, mesh.faces[:, ::-1])
    result = evaluate_frame(depth, K, outward, LANDMARK_PIXELS, landmarks_ct, n_points=1000)
    assert result.surface_flipped and result.residual_mm < 0.01


def test_true_points_are_the_surface_points_seen_at_the_pixels(view):
    mesh, depth, world_from_cam, _ = view
    points = true_points(depth, K, world_from_cam, LANDMARK_PIXELS.astype(float))
    assert Surface(mesh.vertices, mesh.faces).distance(points).max() < 1e-4


def test_read_surface_keeps_the_winding(tmp_path, view):
    mesh = view[0]
    mesh.export(tmp_path / "ct_surface.ply")
    surface = read_surface(tmp_path / "ct_surface.ply")
    assert np.allclose(surface.face_normals, mesh.face_normals, atol=1e-5)
    (tmp_path / "broken.ply").write_text("not a mesh")
    with pytest.raises(ValueError, match="broken.ply"):
        read_surface(tmp_path / "broken.ply")


def test_registered_clouds_and_summary_round_trip(tmp_path, view):
    mesh, depth, world_from_cam, landmarks_ct = view
    surface = Surface(mesh.vertices, mesh.faces)
    result = evaluate_frame(depth, K, surface, LANDMARK_PIXELS, landmarks_ct, n_points=500)
    write_registered_clouds(tmp_path / "clouds.npz", [7], [result])
    with np.load(tmp_path / "clouds.npz") as clouds:
        assert clouds["registered"].shape == (1, 500, 3) and clouds["frame"].tolist() == [7]
        matrix = clouds["ct_from_cam"][0]
        assert np.allclose(transform(matrix, clouds["points_cam"][0]), clouds["registered"][0])
    row = frame_summary(result)
    assert row["residual_mm"] == result.residual_mm and row["tre_mm"] is None
    assert row["initial_tre_mm"] is None
    assert not row["rotation_bound_active"] and row["iterations"] > 1


def test_landmarks_cropped_out_of_the_network_frame_are_left_out(caplog):
    """A raw frame of another aspect ratio is cropped to the network's: landmarks outside are
    left out, and a frame with fewer than 3 inside is skipped."""
    picks = pd.DataFrame({"landmark": [0, 1, 2, 3]})
    pixels = np.array([[10.0, 10.0], [27.5, 97.6], [60.0, 40.0], [100.0, 90.0]])
    with caplog.at_level(logging.WARNING):
        kept, kept_pixels = landmarks_in_frame("v1", 5, picks, pixels, (96, 128))
    assert kept["landmark"].tolist() == [0, 2, 3]
    np.testing.assert_array_equal(kept_pixels, pixels[[0, 2, 3]])
    assert "v1 frame 5: landmark(s) [1] outside the network's 128x96 frame" in caplog.text
    pixels[0] = [-1.0, 10.0]
    kept, _ = landmarks_in_frame("v1", 5, picks, pixels, (96, 128))
    assert kept is None
    assert "2 landmark(s) inside the frame, the similarity fit needs 3; skipped" in caplog.text
