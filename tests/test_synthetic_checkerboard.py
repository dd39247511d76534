"""The calibration video against OpenCV: the board is found and cv2.calibrateCamera recovers the
endoscope of the default dataset (focal length within 0.5 %, distortion within 10 %)."""

import cv2
import numpy as np
import pytest

from endodepth.camera import distort, fov_mask, project_points
from endodepth.geometry import transform
from endodepth.synthetic.checkerboard import Board, board_poses, calibration_video
from endodepth.synthetic.dataset import SyntheticOptions, subject_generators
from endodepth.synthetic.endoscope import make_endoscope
from endodepth.video import read_frames, write_video

BOARD = Board((9, 6), 2.0)
CONFIG = SyntheticOptions()


def default_calibration(subject: str, tmp_path):
    """Camera, board poses and the decoded calibration.mp4 frames of a default subject."""
    rng = subject_generators(CONFIG.seed, subject)
    camera = make_endoscope(rng["endoscope"], CONFIG.width, CONFIG.height)
    cam_from_board, frames = calibration_video(
        camera, BOARD, CONFIG.calibration_frames, rng["calibration_poses"], rng["calibration_noise"]
    )
    write_video(tmp_path / "calibration.mp4", frames, CONFIG.fps)
    return camera, cam_from_board, read_frames(tmp_path / "calibration.mp4")


def find_corners(gray: np.ndarray) -> np.ndarray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, BOARD.inner_corners, flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    return cv2.cornerSubPix(gray, corners, (3, 3), (-1, -1), criteria)


@pytest.mark.parametrize("subject", ["patient1", "patient4", "cadaver1"])
def test_calibrate_camera_recovers_the_endoscope(subject, tmp_path):
    camera, cam_from_board, frames = default_calibration(subject, tmp_path)
    assert len(frames) == CONFIG.calibration_frames
    object_points, image_points, errors = [], [], []
    for frame, pose in zip(frames, cam_from_board, strict=True):
        corners = find_corners(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY))
        if corners is None:
            continue
        true_uv, _ = project_points(transform(pose, BOARD.corners()), camera)
        found = corners.reshape(-1, 2)
        errors.append(min(np.abs(found - true_uv).max(), np.abs(found[::-1] - true_uv).max()))
        object_points.append(BOARD.corners().astype(np.float32))
        image_points.append(corners)
    # OpenCV finds the board in (nearly) every frame, its corners where they were rendered
    assert len(image_points) >= 0.9 * len(frames)
    assert (np.array(errors) < 1.0).mean() >= 0.95
    rms, K, distortion, _, _ = cv2.calibrateCamera(
        object_points, image_points, (camera.width, camera.height), None, None
    )
    distortion = distortion.ravel()
    assert rms < 0.5
    assert abs(K[0, 0] / camera.fx - 1) < 0.005 and abs(K[1, 1] / camera.fy - 1) < 0.005
    assert abs(distortion[0] / camera.distortion[0] - 1) < 0.10
    # the displacement the lens causes, over the field of view, within 10 %
    v, u = np.nonzero(fov_mask(camera))
    xy = (np.stack([u, v], 1)[::50] - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    true_shift = distort(xy, np.array(camera.distortion)) - xy
    found_shift = distort(xy, distortion) - xy
    relative = np.linalg.norm(found_shift - true_shift, axis=1).mean()
    assert relative < 0.10 * np.linalg.norm(true_shift, axis=1).mean()


def test_board_poses_cover_the_image_edges():
    rng = subject_generators(CONFIG.seed, "patient2")
    camera = make_endoscope(rng["endoscope"], CONFIG.width, CONFIG.height)
    cam_from_board = board_poses(rng["calibration_poses"], camera, BOARD, 30)
    uv = np.concatenate(
        [project_points(transform(p, BOARD.corners()), camera)[0] for p in cam_from_board]
    )
    radius = np.linalg.norm(uv - camera.fov_centre, axis=1) / camera.fov_radius
    assert radius.max() > 0.8 and radius.min() < 0.15
    tilts = np.degrees(np.arccos(np.abs(cam_from_board[:, 2, 2])))
    assert tilts.max() > 30.0
