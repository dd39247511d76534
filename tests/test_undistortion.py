"""Undistortion and field-of-view mask against the project's lens model (endodepth.camera); the
already-undistorted path, a given mask and the processing resolution."""

import json

import cv2
import numpy as np
import pytest
from training_data_scene import CAMERA, render_terrain

from endodepth.camera import Camera, fov_mask, project_points, scaled_camera, undistortion_maps
from endodepth.training_data.undistortion import (
    UndistortionOptions,
    frame_from_name,
    frame_name,
    processing_camera,
    raw_fov_mask,
    read_fov_mask,
    read_undistorted,
    to_processing,
    undistorted_camera,
    undistorted_fov_mask,
    write_undistorted,
)

LENS = Camera(
    CAMERA.width, CAMERA.height, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy, CAMERA.distortion
)


@pytest.fixture(scope="module")
def frames():
    return render_terrain(6, seed=2).frames


def test_maps_agree_with_the_lens_model():
    map_x, map_y = undistortion_maps(LENS, undistorted_camera(LENS))
    v, u = np.mgrid[0 : CAMERA.height, 0 : CAMERA.width].astype(np.float64)
    rays = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy, np.ones_like(u)], -1)
    raw, _ = project_points(rays.reshape(-1, 3), CAMERA)
    ref_x, ref_y = raw[:, 0].reshape(u.shape), raw[:, 1].reshape(u.shape)
    assert np.abs(map_x - ref_x).max() < 1e-3
    assert np.abs(map_y - ref_y).max() < 1e-3


def test_raw_mask_finds_the_circular_view(frames):
    found, true = raw_fov_mask(frames, UndistortionOptions().mask_threshold), fov_mask(CAMERA)
    assert (found & true).sum() / (found | true).sum() > 0.98


def test_raw_mask_fills_dark_tissue_inside_the_view(frames):
    dark = frames.copy()
    dark[:, 90:110, 100:130] = 0
    assert raw_fov_mask(dark, UndistortionOptions().mask_threshold)[95:105, 105:125].all()


def test_undistorted_mask_is_eroded_and_inside_the_view():
    maps = undistortion_maps(LENS, undistorted_camera(LENS))
    raw = fov_mask(CAMERA)
    mask = undistorted_fov_mask(raw, maps, erosion_px=3)
    unresolved = undistorted_fov_mask(raw, maps, erosion_px=0)
    assert mask.sum() < unresolved.sum()
    u = np.rint(maps[0][mask]).astype(int)
    v = np.rint(maps[1][mask]).astype(int)
    assert raw[v, u].all()
    # eroded by 3 px: the 3-px neighbours of kept pixels are valid (the image edge is no border)
    padded = np.pad(unresolved, 3, constant_values=True)
    rows, cols = np.nonzero(mask)
    for du, dv in [(3, 0), (-3, 0), (0, 3), (0, -3), (2, 2), (-2, -2)]:
        assert padded[rows + 3 + dv, cols + 3 + du].all()


def test_write_and_read_folder(frames, tmp_path):
    count = write_undistorted(
        tmp_path / "u",
        zip([0, 3, 6, 9, 12, 15], frames, strict=True),
        LENS,
        fov_mask(CAMERA),
        2,
    )
    assert count == 6
    folder = read_undistorted(tmp_path / "u")
    assert folder.image_names() == [frame_name(i) for i in [0, 3, 6, 9, 12, 15]]
    assert frame_from_name("000042.png") == 42
    assert folder.camera() == undistorted_camera(LENS)
    np.testing.assert_allclose(folder.camera().K, CAMERA.K)
    assert json.loads(folder.camera_path.read_text())["width"] == CAMERA.width
    image = folder.read_image(frame_name(3))
    assert image.shape == frames[1].shape and image[folder.mask()].mean() > 20
    assert folder.mask().shape == (CAMERA.height, CAMERA.width)


def test_wrong_frame_size_and_missing_folder_are_explained(frames, tmp_path):
    with pytest.raises(ValueError, match="frame 0 is 120x100 but the camera was calibrated"):
        write_undistorted(tmp_path / "u", [(0, frames[0][::2, ::2])], LENS, fov_mask(CAMERA), 2)
    with pytest.raises(FileNotFoundError, match="rerun the undistort stage"):
        read_undistorted(tmp_path / "missing")


def test_frames_without_distortion_are_written_unchanged_with_the_given_mask(frames, tmp_path):
    pinhole = Camera.pinhole(CAMERA.K, CAMERA.width, CAMERA.height)
    mask = np.zeros((CAMERA.height, CAMERA.width), bool)
    mask[20:180, 30:200] = True  # a given mask, unlike anything computed from the frames
    cv2.imwrite(str(tmp_path / "mask.png"), mask.astype(np.uint8) * 255)
    given = read_fov_mask(tmp_path / "mask.png", pinhole, pinhole)
    write_undistorted(tmp_path / "u", enumerate(frames[:3]), pinhole, given, 0)
    folder = read_undistorted(tmp_path / "u")
    for index in range(3):
        np.testing.assert_array_equal(folder.read_image(frame_name(index)), frames[index])
    np.testing.assert_array_equal(folder.mask(), mask)
    assert folder.camera() == pinhole


def test_processing_resolution_resizes_frames_and_camera(frames, tmp_path):
    camera = processing_camera(LENS, 120)
    assert (camera.width, camera.height) == (120, 100)
    assert camera == scaled_camera(LENS, 120, 100)
    assert processing_camera(LENS, None) == LENS
    small = [to_processing(i, f, LENS, camera, "v.mp4") for i, f in enumerate(frames[:2])]
    np.testing.assert_array_equal(
        small[1], cv2.resize(frames[1], (120, 100), interpolation=cv2.INTER_AREA)
    )
    write_undistorted(tmp_path / "u", enumerate(small), camera, raw_fov_mask(small, 12), 1)
    folder = read_undistorted(tmp_path / "u")
    assert folder.camera() == undistorted_camera(camera)
    assert folder.mask().shape == (100, 120) and folder.read_image(frame_name(1)).shape[:2] == (
        100,
        120,
    )


def test_wrong_sizes_of_frames_and_masks_are_named(frames, tmp_path):
    with pytest.raises(ValueError, match=r"v\.mp4: frame 4 is 120x100 but its camera is 240x200"):
        to_processing(4, frames[0][::2, ::2], LENS, LENS, "v.mp4")
    cv2.imwrite(str(tmp_path / "mask.png"), np.full((100, 120), 255, np.uint8))
    with pytest.raises(
        ValueError, match=r"mask\.png is 120x100 but the camera's frames are 240x200"
    ):
        read_fov_mask(tmp_path / "mask.png", LENS, LENS)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(ValueError, match=r"junk\.png cannot be read"):
        read_fov_mask(tmp_path / "junk.png", LENS, LENS)
