"""Outlier flags of the sparse cloud: Open3D statistical filter, the photometric filter and the
triangulation-angle filter."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from endodepth.geometry import make_pose
from endodepth.training_data.point_filter import (
    PointFilterOptions,
    filter_points,
    mode_window,
    statistical_inliers,
    triangulation_angles,
)
from endodepth.training_data.sfm import SfmModel


def sphere_with_outliers(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    surface = rng.normal(size=(2000, 3))
    surface = 10.0 * surface / np.linalg.norm(surface, axis=1, keepdims=True)
    outliers = rng.uniform(-1, 1, size=(20, 3)) * 10 + rng.choice([-60, 60], size=(20, 3))
    return np.concatenate([surface, outliers]), np.r_[np.ones(2000, bool), np.zeros(20, bool)]


def test_statistical_filter_flags_far_points():
    xyz, truth = sphere_with_outliers()
    inliers = statistical_inliers(xyz, neighbours=20, std_ratio=2.0)
    assert not inliers[~truth].any()
    assert inliers[truth].mean() > 0.97


def test_statistical_filter_against_a_kdtree_reference():
    xyz, _ = sphere_with_outliers(1)
    distances, _ = cKDTree(xyz).query(xyz, k=21)  # itself and 20 neighbours
    mean_distance = distances[:, 1:].mean(axis=1)
    reference = mean_distance <= mean_distance.mean() + 2.0 * mean_distance.std()
    agreement = (statistical_inliers(xyz, 20, 2.0) == reference).mean()
    assert agreement > 0.995


def test_mode_window_holds_the_requested_fraction():
    rng = np.random.default_rng(2)
    values = np.r_[rng.normal(100.0, 5.0, 5000), rng.uniform(400, 600, 20)]
    inside = mode_window(values, keep_fraction=0.99)
    assert inside.mean() >= 0.99
    assert not inside[-20:].any()


def photometric_model() -> tuple[SfmModel, np.ndarray, list[np.ndarray]]:
    """One camera looking down +z at points at depth 20..60; brightness 1 / z^2 but for five."""
    rng = np.random.default_rng(3)
    count, width, height = 60, 200, 160
    u = rng.uniform(10, width - 10, count)
    v = rng.uniform(10, height - 10, count)
    z = rng.uniform(20, 60, count)
    K = np.array([[100.0, 0, 100], [0, 100.0, 80], [0, 0, 1]])
    xyz = np.stack([(u - 100) / 100 * z, (v - 80) / 100 * z, z], axis=1)
    brightness = 200.0 * (20.0 / z) ** 2
    wrong = np.arange(5)
    brightness[wrong] = 250.0
    image = np.zeros((height, width, 3), np.uint8)
    for ui, vi, b in zip(np.rint(u).astype(int), np.rint(v).astype(int), brightness, strict=True):
        image[vi - 3 : vi + 4, ui - 3 : ui + 4] = int(round(b))
    points = pd.DataFrame({"point": np.arange(count) + 100, "x": xyz[:, 0], "y": xyz[:, 1]})
    points = points.assign(z=xyz[:, 2], track_length=2, error_px=0.1)
    observations = pd.DataFrame(
        {"frame_pos": np.repeat([0, 1], count), "point": np.tile(points["point"], 2)}
    ).assign(u=np.tile(u, 2), v=np.tile(v, 2))
    model = SfmModel(
        frame_index=np.array([0, 1]),
        image_names=["000000.png", "000001.png"],
        cam_from_world=np.stack([make_pose(np.eye(3), np.zeros(3))] * 2),
        K=K,
        width=width,
        height=height,
        points=points,
        observations=observations,
    )
    return model, wrong, [image, image]


def test_photometric_filter_flags_points_too_bright_for_their_depth():
    model, wrong, images = photometric_model()
    table = filter_points(
        model,
        PointFilterOptions(methods=("photometric",), keep_fraction=0.9),
        read_image=lambda name: images[int(name[:6])],
    )
    flagged = ~table["inlier_photometric"].to_numpy()
    assert flagged[wrong].all()
    assert flagged.sum() <= len(wrong) + 2


def test_table_keeps_every_point_with_its_flags():
    model, _, images = photometric_model()
    methods = ["statistical", "photometric", "triangulation_angle"]
    table = filter_points(
        model, PointFilterOptions(methods=tuple(methods), neighbours=5), lambda n: images[0]
    )
    assert len(table) == len(model.points)
    flags = [f"inlier_{name}" for name in methods]
    assert list(table.columns[-4:]) == [*flags, "inlier"]
    np.testing.assert_array_equal(table["inlier"], table[flags].all(axis=1))
    with pytest.raises(ValueError, match="unknown point filters"):
        filter_points(model, PointFilterOptions(methods=("median",)))


def stereo_model(baseline: float, depths: np.ndarray) -> SfmModel:
    """Three cameras on the x axis at -b/2, 0, +b/2 looking down +z; points on the z axis."""
    centres = np.array([[-baseline / 2, 0, 0], [0.0, 0, 0], [baseline / 2, 0, 0]])
    poses = np.stack([make_pose(np.eye(3), -c) for c in centres])
    count = len(depths)
    points = pd.DataFrame({"point": np.arange(count) * 7, "x": 0.0, "y": 0.0, "z": depths})
    points = points.assign(track_length=3, error_px=0.1)
    observations = pd.DataFrame(
        {"frame_pos": np.tile([2, 0, 1], count), "point": np.repeat(points["point"], 3)}
    ).assign(u=50.0, v=50.0)
    return SfmModel(
        frame_index=np.arange(3),
        image_names=[f"{i:06d}.png" for i in range(3)],
        cam_from_world=poses,
        K=np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]]),
        width=100,
        height=100,
        points=points,
        observations=observations,
    )


def test_triangulation_angle_is_the_widest_ray_pair():
    depths = np.array([1.0, 5.0, 20.0, 100.0])
    model = stereo_model(2.0, depths)
    expected = np.degrees(2 * np.arctan2(1.0, depths))  # outer cameras, symmetric about the point
    np.testing.assert_allclose(triangulation_angles(model), expected, rtol=1e-12)
    parallax = 100.0 * np.radians(5.0)  # f = 100 px: the parallax of a 5-degree angle
    table = filter_points(
        model,
        PointFilterOptions(
            methods=("triangulation_angle",), min_triangulation_parallax_px=parallax
        ),
    )
    np.testing.assert_allclose(table["triangulation_parallax_px"], 100 * np.radians(expected))
    np.testing.assert_array_equal(table["inlier"], expected >= 5.0 - 1e-9)
    assert table["inlier"].tolist() == [True, True, True, False]


def test_a_point_seen_once_has_no_triangulation_angle():
    model = stereo_model(2.0, np.array([3.0]))
    single = dataclasses.replace(model, observations=model.observations.iloc[:1])
    assert triangulation_angles(single).tolist() == [0.0]
