"""The radial-tangential camera model against OpenCV (projectPoints, undistortPoints,
initUndistortRectifyMap), the camera.json contract (round trip, schema), the intrinsics file
(YAML and JSON, validation) and the resize rule against a resized rendered checkerboard."""

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml
from training_data_scene import board_poses, render_checkerboard

from endodepth.camera import (
    Camera,
    distort,
    fov_mask,
    pixel_rays,
    project_points,
    read_camera,
    read_intrinsics,
    scaled_camera,
    undistort,
    undistort_pixels,
    undistortion_maps,
    write_camera,
)
from endodepth.geometry import transform
from endodepth.training_data.calibration import board_points, find_board

CAMERA = Camera(
    width=320,
    height=288,
    fx=160.3,
    fy=159.1,
    cx=158.2,
    cy=141.7,
    distortion=(-0.31, 0.062, 0.0011, -0.0008, 0.004),
    fov_centre=(157.0, 143.0),
    fov_radius=148.0,
)
DISTORTION = np.array(CAMERA.distortion)


def opencv_project(points_cam: np.ndarray, camera: Camera) -> np.ndarray:
    uv, _ = cv2.projectPoints(
        points_cam.reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        camera.K,
        np.array(camera.distortion),
    )
    return uv.reshape(-1, 2)


def fov_pixels(camera: Camera, step: int = 7) -> np.ndarray:
    v, u = np.nonzero(fov_mask(camera))
    return np.stack([u, v], axis=1)[::step].astype(np.float64)


def test_distort_matches_opencv_projection():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1.3, 1.3, size=(500, 2))
    points = np.concatenate([xy, np.ones((500, 1))], axis=1)
    ours = distort(xy, DISTORTION) * [CAMERA.fx, CAMERA.fy] + [CAMERA.cx, CAMERA.cy]
    np.testing.assert_allclose(ours, opencv_project(points, CAMERA), atol=1e-9)


def test_project_points_matches_opencv_with_depth():
    rng = np.random.default_rng(1)
    points = rng.uniform([-20, -20, 5], [20, 20, 60], size=(400, 3))
    uv, z = project_points(points, CAMERA)
    np.testing.assert_allclose(uv, opencv_project(points, CAMERA), atol=1e-9)
    np.testing.assert_array_equal(z, points[:, 2])


def test_undistort_inverts_distort_over_the_field_of_view():
    uv = fov_pixels(CAMERA)
    xy = undistort_pixels(uv, CAMERA)
    back = distort(xy, DISTORTION) * [CAMERA.fx, CAMERA.fy] + [CAMERA.cx, CAMERA.cy]
    np.testing.assert_allclose(back, uv, atol=1e-8)


def test_undistort_matches_opencv_iterative_undistortion():
    uv = fov_pixels(CAMERA, step=31)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    reference = cv2.undistortPoints(
        uv.reshape(-1, 1, 2), CAMERA.K, DISTORTION, R=None, P=None, criteria=criteria
    ).reshape(-1, 2)
    np.testing.assert_allclose(undistort_pixels(uv, CAMERA), reference, atol=1e-6)


def test_undistort_of_zero_distortion_is_identity():
    xy = np.random.default_rng(2).uniform(-1, 1, (50, 2))
    np.testing.assert_array_equal(undistort(xy, np.zeros(5)), xy)


def test_pixel_rays_project_back_onto_their_pixels():
    rays = pixel_rays(CAMERA)
    assert rays.shape == (CAMERA.height, CAMERA.width, 3)
    np.testing.assert_array_equal(rays[..., 2], 1.0)
    inside = fov_mask(CAMERA)
    v, u = np.nonzero(inside)
    uv = opencv_project(rays[inside] * 7.5, CAMERA)
    np.testing.assert_allclose(uv, np.stack([u, v], axis=1), atol=1e-6)


def test_supersampled_rays_average_to_the_pixel_ray_centre():
    s = 3
    rays = pixel_rays(CAMERA, supersampling=s)
    assert rays.shape == (CAMERA.height * s, CAMERA.width * s, 3)
    centre = rays[1::s, 1::s]
    inside = fov_mask(CAMERA)
    np.testing.assert_allclose(centre[inside], pixel_rays(CAMERA)[inside], atol=1e-12)
    corner_uv = opencv_project(rays[0::s, 0::s][inside], CAMERA)
    v, u = np.nonzero(inside)
    np.testing.assert_allclose(corner_uv, np.stack([u, v], axis=1) - 1.0 / 3.0, atol=1e-6)


def test_fov_mask_is_the_circle():
    mask = fov_mask(CAMERA)
    assert mask[143, 157] and not mask[0, 0] and not mask[143, 157 + 149]
    assert abs(mask.sum() - np.pi * 148.0**2) / (np.pi * 148.0**2) < 0.02


def test_undistortion_maps_follow_the_lens_model():
    pinhole = Camera.pinhole(np.array([[120.0, 0, 160.0], [0, 120.0, 140.0], [0, 0, 1]]), 300, 260)
    map_u, map_v = undistortion_maps(CAMERA, pinhole)
    assert map_u.shape == (260, 300) and map_u.dtype == np.float32
    v, u = np.mgrid[0:260, 0:300].astype(np.float64)
    rays = np.stack([(u - 160.0) / 120.0, (v - 140.0) / 120.0, np.ones_like(u)], axis=-1)
    raw, _ = project_points(rays.reshape(-1, 3), CAMERA)
    np.testing.assert_allclose(map_u, raw[:, 0].reshape(260, 300), atol=2e-3)
    np.testing.assert_allclose(map_v, raw[:, 1].reshape(260, 300), atol=2e-3)


def test_camera_description_round_trip():
    description = CAMERA.to_dict()
    assert description["distortion"] == list(CAMERA.distortion)
    assert Camera.from_dict(description) == CAMERA


def test_camera_file_round_trip(tmp_path):
    pinhole = Camera.pinhole(CAMERA.K, CAMERA.width, CAMERA.height)
    for camera in (CAMERA, pinhole):
        write_camera(tmp_path / "camera.json", camera)
        assert read_camera(tmp_path / "camera.json") == camera
    assert "fov" not in json.loads((tmp_path / "camera.json").read_text())
    np.testing.assert_array_equal(pinhole.K, CAMERA.K)
    assert pinhole.distortion == (0.0,) * 5 and pinhole.fov_radius == np.inf


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("height"), "'height' is a required property"),
        (lambda d: d["K"].update(fx=-160.3), r"K/fx: -160.3 is less than or equal"),
        (lambda d: d["fov"].update(radius=-1.0), "fov/radius"),
        (lambda d: d.update(distortion=[0.1, 0.2]), "distortion"),
    ],
)
def test_bad_camera_file_is_rejected_naming_the_file(tmp_path, change, message):
    description = CAMERA.to_dict()
    change(description)
    (tmp_path / "bad_camera.json").write_text(json.dumps(description))
    with pytest.raises(ValueError, match=rf"bad_camera.json is not a valid camera file.*{message}"):
        read_camera(tmp_path / "bad_camera.json")
    with pytest.raises(ValueError, match="missing.json is not a readable camera file"):
        read_camera(tmp_path / "missing.json")


@pytest.mark.parametrize("k1", [-0.34, -0.22])
def test_strong_barrel_distortion_is_monotonic(k1):
    k2 = 0.45 * k1**2 * 1.4
    radius = np.linspace(0.0, 3.0, 2000)
    distorted = distort(np.stack([radius, np.zeros_like(radius)], -1), [k1, k2, 0, 0, 0])[:, 0]
    assert (np.diff(distorted) > 0).all()


INTRINSICS = {
    "width": 1920,
    "height": 1080,
    "fx": 677.171,
    "fy": 677.171,
    "cx": 872.127,
    "cy": 471.918,
    "distortion": [-0.1, 0.02, 0.001, 0.0],
}


def test_intrinsics_file_in_yaml_and_json_gives_the_camera(tmp_path):
    (tmp_path / "scope.yaml").write_text(
        "# known intrinsics\nwidth: 1920\nheight: 1080\nfx: 677.171\nfy: 677.171\n"
        "cx: 872.127\ncy: 471.918\ndistortion: [-0.1, 0.02, 0.001, 0.0]\n"
    )
    (tmp_path / "scope.json").write_text(json.dumps(INTRINSICS))
    for name in ["scope.yaml", "scope.json"]:
        camera = read_intrinsics(tmp_path / name)
        assert (camera.width, camera.height) == (1920, 1080)
        np.testing.assert_array_equal(
            camera.K, [[677.171, 0, 872.127], [0, 677.171, 471.918], [0, 0, 1]]
        )
        assert camera.distortion == (-0.1, 0.02, 0.001, 0.0, 0.0)  # k3 = 0 when four are given


@pytest.mark.parametrize(
    "change, message",
    [
        ({"fx": None}, "top level: 'fx' is a required property"),
        ({"fy": -677.0}, "fy: -677.0 is less than or equal to the minimum of 0"),
        ({"cx": -3.0}, "cx: -3.0 is less than the minimum of 0"),
        ({"cy": 1200.0}, "cy = 1200.0 lies outside the image"),
        ({"width": 0}, "width: 0 is less than the minimum of 1"),
        ({"distortion": [0.1]}, "distortion: .* is too short"),
        ({"k1": 0.1}, "Additional properties are not allowed"),
    ],
)
def test_bad_intrinsics_file_is_rejected_naming_the_file_and_value(tmp_path, change, message):
    values = {k: v for k, v in (INTRINSICS | change).items() if v is not None}
    path = tmp_path / "scope.yaml"
    path.write_text(yaml.safe_dump(values))
    with pytest.raises(ValueError, match=f"scope.yaml is not a valid intrinsics file: .*{message}"):
        read_intrinsics(path)
    path.write_text("width: [unclosed")
    with pytest.raises(ValueError, match="scope.yaml is not a readable intrinsics file"):
        read_intrinsics(path)


BIG = Camera(
    width=960,
    height=800,
    fx=600.0,
    fy=604.0,
    cx=485.2,
    cy=394.4,
    distortion=(-0.22, 0.05, 0.001, -0.0005, 0.0),
    fov_centre=(480.0, 400.0),
    fov_radius=472.0,
)


@pytest.mark.parametrize("seed", [1, 2])
def test_scaled_camera_predicts_the_corners_of_a_resized_checkerboard(seed):
    """Independent reference: a board rendered at 960x800 through the lens, resized by
    cv2.resize to 240x200; OpenCV's corners there lie where the scaled camera projects them
    (0.04-0.06 px median), and the rule without the half-pixel terms misses by ~0.5 px."""
    frame = render_checkerboard(1, seed=seed, camera=BIG)[0]
    small = cv2.resize(frame, (240, 200), interpolation=cv2.INTER_AREA)
    corners = find_board(small, (9, 6))
    assert corners is not None
    points = transform(board_poses(1, seed, (9, 6), 2.0)[0], board_points((9, 6), 2.0))

    def median_error(camera):
        uv, _ = project_points(points, camera)
        errors = [np.linalg.norm(c - uv, axis=1) for c in (corners, corners[::-1])]
        return min(np.median(e) for e in errors)  # the board is symmetric

    scaled = scaled_camera(BIG, 240, 200)
    assert (scaled.width, scaled.height, scaled.distortion) == (240, 200, BIG.distortion)
    assert median_error(scaled) < 0.15
    assert median_error(replace(scaled, cx=BIG.cx / 4, cy=BIG.cy / 4)) > 0.3
