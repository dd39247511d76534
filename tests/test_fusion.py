"""Fusion of per-frame depth into one model (endodepth.evaluation.fusion), on rendered scenes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from endodepth.evaluation.fusion import (
    FusionGrid,
    FusionOptions,
    cameras_in_ct,
    completeness,
    fuse,
    fusion_evaluation,
    fusion_grid,
    landmark_alignment,
    mesh_arrays,
    orient_toward_cameras,
    true_alignment,
    viewed_points,
)
from endodepth.evaluation.imlop import Similarity, Surface
from endodepth.geometry import backproject, invert, make_pose, project, transform
from endodepth.synthetic.cavity_scene import (
    HEIGHT,
    WIDTH,
    K,
    camera_from_world,
    cavity_mesh,
    render_depth,
)
from endodepth.synthetic.render import make_scene

VOXEL = 0.4


def cavity_views(count: int) -> np.ndarray:
    """``(count, 4, 4)`` cam_from_world poses: the cavity scene's camera moved along +x (its
    viewing direction) by up to 4 mm and turned by up to 12 degrees."""
    world_from_cam = invert(camera_from_world())
    poses = []
    for k in range(count):
        turn = Rotation.from_euler("yx", [12.0 * np.sin(k), 6.0 * np.cos(k)], degrees=True)
        rotation = world_from_cam[:3, :3] @ turn.as_matrix()
        centre = world_from_cam[:3, 3] + np.array([4.0 * k / count, 0.5 * np.sin(k), 0.0])
        poses.append(invert(make_pose(rotation, centre)))
    return np.stack(poses)


@pytest.fixture(scope="module")
def fused_cavity():
    mesh = cavity_mesh(6)
    poses = cavity_views(8)
    depth = np.stack([render_depth(mesh, pose) for pose in poses])
    images = np.full(depth.shape + (3,), 128, dtype=np.uint8)
    mask = np.ones((HEIGHT, WIDTH), dtype=bool)
    grid = FusionGrid(voxel=VOXEL, truncation=4 * VOXEL, max_depth=60.0)
    fused = fuse("cavity", depth, images, mask, K, poses, grid, min_weight=1.0)
    return mesh, poses, mask, fused, (depth, images, grid)


def test_fusion_of_true_depths_at_true_poses_recovers_the_surface_within_a_voxel(fused_cavity):
    mesh, poses, mask, fused, _ = fused_cavity
    vertices, triangles = mesh_arrays(fused)
    distance = Surface(mesh.vertices, mesh.faces).distance(vertices)
    assert len(vertices) > 1000
    assert np.percentile(distance, 99) < VOXEL
    assert distance.mean() < 0.35 * VOXEL
    viewed = viewed_points(make_scene(mesh.vertices, mesh.faces), K, mask, poses, 60.0, 0.5)
    # what is missed lies at grazing angles and view borders, where TSDF fusion carves
    assert completeness(viewed, vertices, triangles, VOXEL) > 0.93


def test_fusion_gives_the_same_mesh_in_the_same_order_every_run(fused_cavity):
    _, poses, mask, fused, (depth, images, grid) = fused_cavity
    again = fuse("cavity", depth, images, mask, K, poses, grid, min_weight=1.0)
    for first, second in zip(mesh_arrays(fused), mesh_arrays(again), strict=True):
        np.testing.assert_array_equal(first, second)


def test_fused_normals_are_turned_toward_the_cameras(fused_cavity):
    _, poses, _, fused, _ = fused_cavity
    centres = np.stack([invert(pose)[:3, 3] for pose in poses])
    fused.triangles = type(fused.triangles)(np.asarray(fused.triangles)[:, ::-1])  # wrong side
    orient_toward_cameras(fused, centres)
    vertices, normals = np.asarray(fused.vertices), np.asarray(fused.vertex_normals)
    toward = centres.mean(axis=0) - vertices
    assert np.mean(np.sum(normals * toward, axis=1) > 0) > 0.9


def test_landmark_alignment_through_the_poses_recovers_the_similarity(fused_cavity):
    mesh, poses, _, fused, _ = fused_cavity
    ct_from_world = Similarity(2.5, Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix(), np.ones(3))
    pixels = np.array([[50.0, 40.0], [110.0, 40.0], [80.0, 64.0], [50.0, 90.0]] * 2)
    frames = np.array([0, 1, 2, 3, 4, 5, 6, 7])
    depth = np.stack([render_depth(mesh, poses[f]) for f in frames])
    world_points = np.stack(
        [
            transform(invert(poses[f]), backproject(d, K)[int(v), int(u)])
            for f, d, (u, v) in zip(frames, depth, pixels, strict=True)
        ]
    )
    alignment, hits = landmark_alignment(
        fused, K, poses[frames], pixels, ct_from_world.apply(world_points)
    )
    assert hits == 8
    assert alignment.scale == pytest.approx(2.5, rel=0.02)
    error = np.linalg.norm(
        alignment.apply(world_points) - ct_from_world.apply(world_points), axis=1
    )
    assert error.max() < 2.5 * VOXEL  # within a voxel of the model, in CT units


def test_sfm_cameras_carried_to_ct_see_the_same_pixels_and_the_true_pose_is_recovered():
    poses = cavity_views(6)
    ct_from_world = Similarity(3.0, Rotation.from_rotvec([0.1, 0.5, -0.3]).as_matrix(), np.ones(3))
    cam_from_ct = cameras_in_ct(poses, ct_from_world)
    np.testing.assert_allclose(
        cam_from_ct[:, :3, :3] @ cam_from_ct[:, :3, :3].transpose(0, 2, 1),
        np.broadcast_to(np.eye(3), (6, 3, 3)),
        atol=1e-12,
    )
    world_point = np.array([[5.0, 1.0, 0.0]])
    for sfm, ct in zip(poses, cam_from_ct, strict=True):
        uv_sfm, z_sfm = project(transform(sfm, world_point), K)
        uv_ct, z_ct = project(transform(ct, ct_from_world.apply(world_point)), K)
        np.testing.assert_allclose(uv_ct, uv_sfm, atol=1e-9)
        np.testing.assert_allclose(z_ct, 3.0 * z_sfm, rtol=1e-12)
    recovered = true_alignment(poses, cam_from_ct)
    assert recovered.scale == pytest.approx(3.0, rel=1e-9)
    np.testing.assert_allclose(recovered.rotation, ct_from_world.rotation, atol=1e-9)


def sphere(radius: float = 10.0) -> trimesh.Trimesh:
    ball = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    return trimesh.Trimesh(ball.vertices, ball.faces[:, ::-1], process=False)  # facing inward


def half(mesh: trimesh.Trimesh, upper: bool) -> trimesh.Trimesh:
    z = mesh.vertices[mesh.faces].mean(axis=1)[:, 2]
    return trimesh.Trimesh(mesh.vertices, mesh.faces[(z > 0) == upper], process=False)


def test_completeness_of_a_half_sphere_model_is_the_half_and_a_threshold_band():
    ball = sphere(10.0)
    points, _ = trimesh.sample.sample_surface_even(ball, 4000, seed=0)
    upper = half(ball, upper=True)
    # points with z > -1 mm are within 1 mm of the upper half: a zone of height 11 of 20 mm,
    # and a sphere zone's area is proportional to its height (Archimedes)
    assert completeness(points, upper.vertices, upper.faces, 1.0) == pytest.approx(0.55, abs=0.02)


def test_viewed_region_is_the_seen_half_of_a_sphere_and_completeness_follows_it():
    ball = sphere()
    wide = np.array([[40.0, 0.0, 79.5], [0.0, 40.0, 63.5], [0.0, 0.0, 1.0]])
    mask = np.ones((HEIGHT, WIDTH), dtype=bool)
    at_centre = np.eye(4)[None]  # camera at the centre, looking along +z
    viewed = viewed_points(make_scene(ball.vertices, ball.faces), wide, mask, at_centre, 50.0, 0.3)
    assert len(viewed) > 1000
    assert viewed[:, 2].min() > 3.0  # all in the half the camera faces
    seen, unseen = half(ball, upper=True), half(ball, upper=False)
    assert completeness(viewed, seen.vertices, seen.faces, 1.0) == 1.0
    assert completeness(viewed, unseen.vertices, unseen.faces, 1.0) == 0.0
    # z-depth is 10 mm cos(angle off axis) >= 3.6 mm inside the 68.7-degree corner rays
    near = viewed_points(make_scene(ball.vertices, ball.faces), wide, mask, at_centre, 3.0, 0.3)
    assert len(near) == 0


def test_an_empty_volume_names_the_video_and_the_cause():
    depth = np.zeros((4, HEIGHT, WIDTH), dtype=np.float32)
    images = np.zeros(depth.shape + (3,), dtype=np.uint8)
    mask = np.ones((HEIGHT, WIDTH), dtype=bool)
    with pytest.raises(ValueError, match=r"video v7: the TSDF volume of 4 frames is empty"):
        fuse("v7", depth, images, mask, K, cavity_views(4), FusionGrid(0.4, 1.6, 60.0), 3.0)


def test_too_few_registered_frames_names_the_video_and_the_cause():
    class FewFrames:
        def __len__(self) -> int:
            return 4

    with pytest.raises(ValueError, match=r"video v3: SfM registered 4 frames; fusion needs at "):
        fusion_evaluation("v3", None, None, FewFrames(), None, None, None, FusionOptions(), None)


def test_the_volume_follows_the_depth_range_rule():
    grid = fusion_grid(6.4, FusionOptions())
    assert (grid.voxel, grid.truncation, grid.max_depth) == pytest.approx((0.2, 0.8, 12.8))
