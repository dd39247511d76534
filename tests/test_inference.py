"""Inference on any camera (the application phase): the resolution rule, predict_depth, the
inference folder and its preview video."""

import json

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from scipy.ndimage import map_coordinates

from endodepth.camera import Camera, write_camera
from endodepth.geometry import backproject
from endodepth.inference import (
    InferenceOptions,
    depth_png,
    network_view,
    predict_depth,
    write_inference,
)
from endodepth.learning.model import FCDenseNet, ModelOptions
from endodepth.training_data.sparse_data import SparseDataOptions
from endodepth.training_data.undistortion import frame_name, read_undistorted

SMALL = ModelOptions(first_channels=8, growth=4, down_layers=(1,) * 4, up_layers=(1,) * 4)
SMALL = ModelOptions(**{**SMALL.to_dict(), "bottleneck_layers": 1, "output": "abs"})
HEIGHT, WIDTH = 48, 64  # the training grid of these tests


def camera(scale: float) -> Camera:
    """A 480x400 pinhole camera with a circular field of view, resized by ``scale``
    (OpenCV pixel centres: ``u -> (u + 0.5) s - 0.5``)."""
    fx, fy, cx, cy, cu, cv, radius = 300.0, 302.0, 243.1, 197.6, 240.0, 200.0, 180.0
    return Camera(
        width=round(480 * scale),
        height=round(400 * scale),
        fx=fx * scale,
        fy=fy * scale,
        cx=(cx + 0.5) * scale - 0.5,
        cy=(cy + 0.5) * scale - 0.5,
        fov_centre=((cu + 0.5) * scale - 0.5, (cv + 0.5) * scale - 0.5),
        fov_radius=radius * scale,
    )


def plane_depth(K: np.ndarray, height: int, width: int) -> np.ndarray:
    """z-depth ``(H, W)`` of the tilted plane ``n . X = d`` seen through ``K`` (float64)."""
    normal, distance = np.array([0.3, -0.2, 1.0]), 40.0
    uv = np.stack(np.meshgrid(np.arange(width), np.arange(height)), axis=-1).astype(np.float64)
    rays = np.concatenate([uv, np.ones((height, width, 1))], axis=-1) @ np.linalg.inv(K).T
    return distance / (rays @ normal)


def texture(cam: Camera, seed: int = 0) -> np.ndarray:
    noise = np.random.default_rng(seed).random((cam.height // 8, cam.width // 8, 3))
    big = cv2.resize(noise.astype(np.float32), (cam.width, cam.height), cv2.INTER_CUBIC)
    return np.clip(big * 255, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("scale", [1.0, 0.5, 1.5])
def test_depth_on_the_network_grid_backprojects_to_the_same_plane(scale):
    """The plane's depth computed on the network grid with the rule's intrinsics, brought back
    to the camera's grid, back-projects with the camera's own K onto the plane, at any camera
    resolution (a wrong crop offset or scale would tilt or shift the points off it)."""
    cam = camera(scale)
    view = network_view(cam, None, HEIGHT, WIDTH)
    depth = view.undistorted_depth(plane_depth(view.K, HEIGHT, WIDTH))
    assert depth.shape == (cam.height, cam.width)
    valid = np.isfinite(depth)
    assert valid.sum() > 0.95 * view.fov.sum() and not valid[~view.fov].any()
    points = backproject(depth.astype(np.float64), cam.K)[valid]
    residual = np.abs(points @ np.array([0.3, -0.2, 1.0]) - 40.0) / 40.0
    # The edge pixels outside the outermost network pixel centres hold the edge value.
    assert np.median(residual) < 1e-4 and residual.max() < 5e-3


def test_upsampled_depth_is_bilinear_in_the_grid_mapping():
    """undistorted_depth samples the network depth at GridMapping's network coordinates of each
    pixel (independent reference: scipy's bilinear map_coordinates)."""
    cam = camera(1.0)
    view = network_view(cam, None, HEIGHT, WIDTH)
    network = np.random.default_rng(1).random((HEIGHT, WIDTH)).astype(np.float32) + 1.0
    depth = view.undistorted_depth(network)
    v, u = np.nonzero(np.isfinite(depth))
    uv = view.grid.network_from_cropped(
        view.grid.cropped_from_undistorted(np.stack([u, v], 1).astype(np.float64))
    )
    inner = (uv > 0).all(1) & (uv[:, 0] < WIDTH - 1) & (uv[:, 1] < HEIGHT - 1)
    reference = map_coordinates(network.astype(np.float64), [uv[inner, 1], uv[inner, 0]], order=1)
    np.testing.assert_allclose(depth[v[inner], u[inner]], reference, rtol=1e-4)


def model() -> FCDenseNet:
    torch.manual_seed(0)
    return FCDenseNet(SMALL).eval()


def test_predict_depth_on_a_resized_camera_gives_the_same_points():
    """A frame and its copy resized by 1/2 (another size than the training grid, and than each
    other) give depth on their own grids whose back-projections agree."""
    big, small = camera(1.0), camera(0.5)
    image = texture(big)
    net = model()
    depth_big, cam_big = predict_depth(net, image, big, height=HEIGHT, width=WIDTH)
    resized = cv2.resize(image, (small.width, small.height), interpolation=cv2.INTER_AREA)
    depth_small, cam_small = predict_depth(net, resized, small, height=HEIGHT, width=WIDTH)
    assert cam_big == big and cam_small == small
    assert depth_big.shape == (400, 480) and depth_small.shape == (200, 240)
    assert np.nanstd(depth_small) > 1e-3  # the network's output varies over the frame
    points_small = backproject(np.nan_to_num(depth_small).astype(np.float64), small.K)
    # The same ray in the big camera, its depth there, then its 3D point.
    rays = points_small / points_small[..., 2:3].clip(1e-9)
    uv_big = (rays @ big.K.T)[..., :2]
    z_big = map_coordinates(
        np.nan_to_num(depth_big).astype(np.float64), [uv_big[..., 1], uv_big[..., 0]], order=1
    )
    both = np.isfinite(depth_small) & (z_big > 0)
    assert both.sum() > 0.5 * np.isfinite(depth_small).sum()
    points_big = rays[both] * z_big[both, None]
    distance = np.linalg.norm(points_big - points_small[both], axis=-1)
    assert np.median(distance / np.linalg.norm(points_small[both], axis=-1)) < 0.02


def test_predict_depth_rejects_a_mismatched_image_or_a_distorted_camera():
    cam = camera(0.5)
    with pytest.raises(ValueError, match="does not match the camera"):
        predict_depth(model(), np.zeros((10, 10, 3), np.uint8), cam, height=HEIGHT, width=WIDTH)
    distorted = Camera(**{**cam.__dict__, "distortion": (-0.3, 0.1, 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="undistort"):
        predict_depth(model(), texture(cam), distorted, height=HEIGHT, width=WIDTH)
    with pytest.raises(ValueError, match="mask"):
        predict_depth(model(), texture(cam), cam, np.ones((5, 5), bool), height=48, width=64)


def test_depth_png_round_trip():
    depth = np.array([[np.nan, 0.5], [2.0, 1.25]], dtype=np.float32)
    png, scale = depth_png(depth)
    assert png.dtype == np.uint16 and png[0, 0] == 0 and png[1, 0] == 65535
    np.testing.assert_allclose(png[[0, 1, 1], [1, 0, 1]] * scale, [0.5, 2.0, 1.25], rtol=1e-4)


def undistorted_folder(root, cam: Camera, frames: int):
    """An ``undistort`` stage folder of ``frames`` textured frames of ``cam``."""
    (root / "images").mkdir(parents=True)
    for index in range(frames):
        image = cv2.cvtColor(texture(cam, seed=index), cv2.COLOR_RGB2BGR)
        assert cv2.imwrite(str(root / "images" / frame_name(3 * index)), image)
    mask = network_view(cam, None, HEIGHT, WIDTH).fov
    assert cv2.imwrite(str(root / "fov_mask.png"), mask.astype(np.uint8) * 255)
    write_camera(root / "camera.json", Camera.pinhole(cam.K, cam.width, cam.height))
    return read_undistorted(root)


def test_inference_folder_and_its_preview_video(tmp_path):
    """write_inference writes every frame's depth (npz, 16-bit PNG, PLY) and a preview that
    OpenCV reads back frame for frame."""
    cam = camera(0.5)
    undistorted = undistorted_folder(tmp_path / "undistorted", cam, 5)
    out = tmp_path / "inference"
    options = InferenceOptions(batch_size=2, point_clouds=True, preview_height=64)
    network = SparseDataOptions(height=HEIGHT, width=WIDTH)
    assert write_inference(out, undistorted, model(), network, options) == 5
    frames = pd.read_csv(out / "frames.tsv", sep="\t")
    assert frames["frame"].tolist() == [0, 3, 6, 9, 12]
    with np.load(out / "depth/000006.npz") as data:
        depth, K = data["depth"], data["K"]
    assert depth.shape == (cam.height, cam.width) and depth.dtype == np.float32
    np.testing.assert_allclose(K, cam.K)
    expected, _ = predict_depth(model(), undistorted.read_image("000006.png"), cam, None,
                                height=HEIGHT, width=WIDTH)  # fmt: skip
    fov = undistorted.mask()
    np.testing.assert_allclose(depth[fov], expected[fov], rtol=1e-5)
    png = cv2.imread(str(out / "depth_png/000006.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and png.shape == depth.shape
    scale = frames.set_index("frame").loc[6, "depth_png_scale"]
    valid = png > 0
    np.testing.assert_allclose(png[valid] * scale, depth[valid], rtol=1e-3, atol=2 * scale)
    assert len(list((out / "points").glob("*.ply"))) == 5
    assert json.loads((out / "inference.json").read_text())["frames"] == 5
    capture = cv2.VideoCapture(str(out / "preview.mp4"))
    read = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        read.append(frame)
    capture.release()
    assert len(read) == 5 and read[0].shape[0] == 64 and read[0].shape[1] % 2 == 0
    assert read[0].std() > 5  # a picture, not a blank frame
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary folder was renamed


def test_network_grid_is_the_training_resolution_unless_set():
    training = SparseDataOptions(height=64, width=96)
    assert InferenceOptions().grid(training) == (64, 96)
    assert InferenceOptions(height=128, width=160).grid(training) == (128, 160)


def test_a_frame_of_another_size_is_named(tmp_path):
    cam = camera(0.5)
    undistorted = undistorted_folder(tmp_path / "undistorted", cam, 2)
    assert cv2.imwrite(str(undistorted.images / frame_name(3)), np.zeros((20, 30, 3), np.uint8))
    network = SparseDataOptions(height=HEIGHT, width=WIDTH)
    with pytest.raises(ValueError, match="000003.png.*does not match the camera"):
        write_inference(tmp_path / "out", undistorted, model(), network, InferenceOptions())
    assert not (tmp_path / "out").exists()


def test_a_damaged_undistorted_frame_is_named_once(tmp_path):
    cam = camera(0.5)
    undistorted = undistorted_folder(tmp_path / "undistorted", cam, 2)
    path = undistorted.images / frame_name(3)
    path.write_bytes(path.read_bytes()[:200])  # a PNG cut short
    network = SparseDataOptions(height=HEIGHT, width=WIDTH)
    with pytest.raises(ValueError) as error:
        write_inference(tmp_path / "out", undistorted, model(), network, InferenceOptions())
    message = str(error.value)
    assert message.startswith(f"undistorted frame {path} cannot be read as an image")
    assert message.count("000003.png") == 1 and message.endswith(
        "rerun the undistort stage for this video"
    )
    assert not (tmp_path / "out").exists()
