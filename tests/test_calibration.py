"""Calibration: rendered boards with a known lens, real capsule-endoscope photos (a folder of
photos read as a frame folder), and known intrinsics without a board."""

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from training_data_scene import CAMERA, board_poses, render_checkerboard

from endodepth.camera import Camera, fov_mask, project_points, undistort_pixels
from endodepth.geometry import transform
from endodepth.training_data.calibration import (
    CalibrationError,
    CalibrationOptions,
    Checkerboard,
    board_points,
    calibrate_camera,
    find_board,
    known_calibration,
    load_calibration,
    save_calibration,
)
from endodepth.video import iter_frames

# Shared data beside the repository (../shared), or where ENDODEPTH_SHARED points.
SHARED = Path(os.environ.get("ENDODEPTH_SHARED", Path(__file__).resolve().parents[2] / "shared"))
MIROCAM = SHARED / "data" / "endoslam_capsule_calib" / "MiroCam"
BOARD = Checkerboard((9, 6), 2.0)


@pytest.fixture(scope="module")
def rendered_calibration():
    return calibrate_camera(render_checkerboard(30, seed=3), BOARD, CalibrationOptions(min_views=5))


def test_recovers_rendered_intrinsics(rendered_calibration):
    c = rendered_calibration
    assert c.camera.K[0, 0] == pytest.approx(CAMERA.fx, rel=0.01)
    assert c.camera.K[1, 1] == pytest.approx(CAMERA.fy, rel=0.01)
    assert np.hypot(c.camera.K[0, 2] - CAMERA.cx, c.camera.K[1, 2] - CAMERA.cy) < 1.5
    assert c.rms_px < 0.5
    assert c.views_used == c.boards_found >= 15


def test_undistortion_matches_the_true_lens(rendered_calibration):
    """Rays of the raw pixels inside the view, estimated lens vs the true one (camera.py)."""
    c = rendered_calibration
    v, u = np.nonzero(fov_mask(CAMERA))
    pick = np.random.default_rng(0).choice(len(u), 2000, replace=False)
    uv = np.stack([u[pick], v[pick]], axis=1).astype(np.float64)
    estimated = cv2.undistortPoints(
        uv[:, None], c.camera.K, np.asarray(c.camera.distortion)
    ).reshape(-1, 2)
    true = undistort_pixels(uv, CAMERA)
    error_px = np.linalg.norm((estimated - true) * [CAMERA.fx, CAMERA.fy], axis=1)
    assert np.median(error_px) < 1.2
    assert np.percentile(error_px, 95) < 2.5


@pytest.mark.skipif(
    not MIROCAM.is_dir(),
    reason=f"real calibration photos not found at {MIROCAM} (set ENDODEPTH_SHARED)",
)
def test_real_capsule_photos_against_the_makers_matlab_result():
    photos = list(iter_frames(MIROCAM))  # pad_Mirocam_calib_2mm__1.jpg .. __10.jpg
    assert [index for index, _ in photos] == list(range(1, 11))
    c = calibrate_camera(
        (image for _, image in photos),
        Checkerboard((7, 6), 2.0),
        CalibrationOptions(min_views=8, detector="sb"),
    )
    assert c.boards_found == 10
    # MATLAB pinhole result (SOURCE.txt): fx 159.59, fy 159.22, cx 160.93, cy 162.17 (0-based).
    assert c.camera.K[0, 0] == pytest.approx(159.59, rel=0.05)
    assert c.camera.K[1, 1] == pytest.approx(159.22, rel=0.05)
    assert np.hypot(c.camera.K[0, 2] - 160.93, c.camera.K[1, 2] - 162.17) < 8.0
    assert np.asarray(c.camera.distortion)[0] == pytest.approx(-0.232, abs=0.03)
    assert c.rms_px < 0.8


@pytest.mark.parametrize("detector", ["sb", "classic"])
def test_corners_are_subpixel_accurate(detector):
    """Detected corners against the board corners projected through the true lens."""
    frame = render_checkerboard(1, seed=1)[0]
    cam_from_board = board_poses(1, 1, (9, 6), 2.0)[0]
    true_uv, _ = project_points(transform(cam_from_board, board_points((9, 6), 2.0)), CAMERA)
    corners = find_board(frame, (9, 6), detector)
    assert corners is not None
    error = np.linalg.norm(corners - true_uv, axis=1)
    reversed_error = np.linalg.norm(corners[::-1] - true_uv, axis=1)  # the board is symmetric
    assert min(np.median(error), np.median(reversed_error)) < 0.15


def test_too_few_boards_names_the_video_and_the_counts():
    frames = list(render_checkerboard(3, seed=1)) + [np.full((200, 240, 3), 90, np.uint8)] * 4
    with pytest.raises(CalibrationError, match=r"calib\.mp4: .* found in 3 of 7 frames, .*8"):
        calibrate_camera(frames, BOARD, CalibrationOptions(min_views=8), source="calib.mp4")


def test_json_round_trip(rendered_calibration, tmp_path):
    save_calibration(tmp_path / "calibration.json", rendered_calibration)
    loaded = load_calibration(tmp_path / "calibration.json")
    np.testing.assert_array_equal(loaded.camera.K, rendered_calibration.camera.K)
    assert loaded.camera == rendered_calibration.camera
    assert loaded.rms_px == rendered_calibration.rms_px
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="bad.json is not a valid calibration file"):
        load_calibration(tmp_path / "bad.json")


def test_known_intrinsics_round_trip_without_fit_figures(tmp_path):
    camera = Camera(width=320, height=240, fx=200.0, fy=201.0, cx=160.5, cy=119.0)
    save_calibration(tmp_path / "calibration.json", known_calibration(camera))
    loaded = load_calibration(tmp_path / "calibration.json")
    assert loaded.camera == camera
    assert (loaded.rms_px, loaded.views_used, loaded.boards_found) == (None, None, None)
