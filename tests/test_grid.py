"""The grid mapping (raw -> undistorted -> cropped -> network grid) against OpenCV and against
the former formula from the ratio of the undistorted and training intrinsics; grid.json."""

import json

import cv2
import numpy as np
import pytest

from endodepth.camera import Camera
from endodepth.geometry import pixel_grid
from endodepth.grid import CropBox, GridMapping, crop_intrinsics, read_grid, write_grid
from endodepth.training_data.sparse_data import crop_box, network_grid

RAW = Camera(320, 288, 180.0, 182.0, 161.0, 142.5, (-0.28, 0.09, 0.001, -0.0005, 0.0))
UNDISTORTED = Camera.pinhole(RAW.K, RAW.width, RAW.height)
CROP = CropBox(x0=29, y0=21, width=262, height=196)
NETWORK_K = crop_intrinsics(UNDISTORTED.K, CROP, 96, 128)
GRID = GridMapping(RAW, UNDISTORTED, CROP, Camera.pinhole(NETWORK_K, 128, 96))


def network_pixels() -> np.ndarray:
    return pixel_grid(96, 128).reshape(-1, 2) + 0.25


def test_crop_and_resize_match_the_ratio_of_intrinsics():
    """The former evaluation.Grid mapping: (uv - c) * f_undistorted / f_network + c'."""
    uv = network_pixels()
    scale = np.diag(UNDISTORTED.K)[:2] / np.diag(NETWORK_K)[:2]
    former = (uv - NETWORK_K[:2, 2]) * scale + UNDISTORTED.K[:2, 2]
    undistorted = GRID.undistorted_from_cropped(GRID.cropped_from_network(uv))
    np.testing.assert_allclose(undistorted, former, rtol=0, atol=1e-9)
    back = GRID.network_from_cropped(GRID.cropped_from_undistorted(former))
    np.testing.assert_allclose(back, uv, rtol=0, atol=1e-9)


def test_network_pixels_see_the_rays_of_the_network_intrinsics():
    """Raw pixels of network-grid pixels = OpenCV projection of their pinhole rays."""
    uv = network_pixels()
    rays = np.concatenate(
        [(uv - NETWORK_K[:2, 2]) / np.diag(NETWORK_K)[:2], np.ones((len(uv), 1))], 1
    )
    zero = np.zeros(3)
    expected = cv2.projectPoints(rays, zero, zero, RAW.K, np.asarray(RAW.distortion))[0][:, 0]
    np.testing.assert_allclose(GRID.raw_from_network(uv), expected, rtol=0, atol=1e-6)


def test_raw_and_undistorted_pixels_agree_with_opencv_maps():
    map_u, map_v = cv2.initUndistortRectifyMap(
        RAW.K, np.asarray(RAW.distortion), None, UNDISTORTED.K, (320, 288), cv2.CV_32FC1
    )
    uv = pixel_grid(288, 320)
    raw = GRID.raw_from_undistorted(uv)
    np.testing.assert_allclose(raw[..., 0], map_u, atol=2e-3)
    np.testing.assert_allclose(raw[..., 1], map_v, atol=2e-3)


def test_raw_to_network_and_back_round_trip():
    """Raw -> undistorted is cv2.undistortPoints with its default 5 iterations (as landmarks
    always were mapped): exact to 1e-6 px near the centre, within 0.02 px in the corners (network pixels)."""
    uv = network_pixels()[::7]
    raw = GRID.raw_from_network(uv)
    error = np.abs(GRID.network_from_raw(raw) - uv).max(axis=1)
    centre = np.hypot(*(uv - [63.5, 47.5]).T) < 15
    assert error[centre].max() < 1e-6 and error.max() < 0.02
    former = cv2.undistortPoints(
        raw.reshape(-1, 1, 2), RAW.K, np.asarray(RAW.distortion), P=UNDISTORTED.K
    )[:, 0]
    np.testing.assert_array_equal(GRID.undistorted_from_raw(raw), former)


def test_network_grid_uses_the_crop_box_of_the_mask():
    v, u = np.mgrid[0:288, 0:320]
    mask = np.hypot(u - 160, v - 140) <= 120
    grid = network_grid(RAW, UNDISTORTED, mask, 96, 128)
    assert grid.crop == crop_box(mask, 96, 128) and (grid.height, grid.width) == (96, 128)


def test_grid_file_round_trip_and_rejection(tmp_path):
    write_grid(tmp_path / "grid.json", GRID)
    assert read_grid(tmp_path / "grid.json") == GRID
    description = json.loads((tmp_path / "grid.json").read_text())
    description["crop"]["width"] = 0
    (tmp_path / "bad_grid.json").write_text(json.dumps(description))
    with pytest.raises(ValueError, match="bad_grid.json is not a valid grid file.*crop/width"):
        read_grid(tmp_path / "bad_grid.json")
    description = json.loads((tmp_path / "grid.json").read_text())
    del description["raw_camera"]["K"]["cx"]
    (tmp_path / "bad_grid.json").write_text(json.dumps(description))
    with pytest.raises(ValueError, match="raw_camera/K: 'cx' is a required property"):
        read_grid(tmp_path / "bad_grid.json")
