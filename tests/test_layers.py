"""The custom layers against independent float64 references (OpenCV, numpy, rendered depth)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from endodepth.geometry import backproject, invert, make_pose, relative_pose
from endodepth.learning.layers import DepthScaling, DepthWarping, FlowFromDepth, backproject_depth
from endodepth.synthetic.render import pinhole_depth
from endodepth.synthetic.surface_scene import circular_mask, intrinsics, look_down, surface_mesh


def random_rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    rotation, _ = cv2.Rodrigues(axis / np.linalg.norm(axis) * rng.uniform(0, max_angle))
    return rotation


def test_flow_from_depth_matches_opencv_projection() -> None:
    rng = np.random.default_rng(1)
    batch, height, width = 3, 12, 16
    depths, Ks, poses, expected = [], [], [], []
    for _ in range(batch):
        K = np.array(
            [
                [rng.uniform(10, 30), 0, rng.uniform(6, 10)],
                [0, rng.uniform(10, 30), rng.uniform(4, 8)],
                [0, 0, 1.0],
            ]
        )
        depth = rng.uniform(2.0, 5.0, size=(height, width))
        T_k_from_j = make_pose(random_rotation(rng, 0.3), rng.normal(scale=0.3, size=3))
        points = backproject(depth, K).reshape(-1, 3)
        rvec, _ = cv2.Rodrigues(T_k_from_j[:3, :3])
        uv_k, _ = cv2.projectPoints(points, rvec, T_k_from_j[:3, 3], K, None)
        v, u = np.mgrid[0:height, 0:width]
        flow = (uv_k.reshape(height, width, 2) - np.stack([u, v], -1)) / [width, height]
        depths.append(depth)
        Ks.append(K)
        poses.append(T_k_from_j)
        expected.append(flow.transpose(2, 0, 1))
    flow = FlowFromDepth()(
        torch.tensor(np.stack(depths))[:, None],
        torch.tensor(np.stack(Ks)),
        torch.tensor(np.stack(poses)),
    )
    np.testing.assert_allclose(flow.numpy(), np.stack(expected), rtol=0, atol=1e-10)


@pytest.fixture(scope="module")
def rendered_pair() -> dict[str, np.ndarray]:
    """True depths of two frames about 12 registered frames apart (~5.6 mm, rotated), 96x128."""
    height, width = 96, 128
    scene = surface_mesh()
    K = intrinsics(height, width)
    cam_j = look_down(np.array([0.0, 0.0, 0.0]), 0.0, (0.05, -0.03))
    cam_k = look_down(np.array([5.0, 2.0, 1.5]), 0.15, (-0.04, 0.08))
    return {
        "depth_j": pinhole_depth(scene, K, cam_j, height, width),
        "depth_k": pinhole_depth(scene, K, cam_k, height, width),
        "K": K,
        "T_k_from_j": relative_pose(cam_j, cam_k),
        "mask": circular_mask(height, width),
    }


def as_batch(*arrays: np.ndarray) -> list[torch.Tensor]:
    return [torch.tensor(a, dtype=torch.float64)[None] for a in arrays]


def test_depth_warping_of_true_depth_matches_frame_j(rendered_pair: dict) -> None:
    p = rendered_pair
    depth_j, depth_k, mask, K, T = as_batch(
        p["depth_j"][None], p["depth_k"][None], p["mask"][None], p["K"], p["T_k_from_j"]
    )
    warped, points, valid = DepthWarping()(depth_j, depth_k, mask, K, T)
    inside = valid[0, 0].numpy() > 0
    assert inside.mean() > 0.3
    relative = np.abs(warped[0, 0].numpy() - p["depth_j"])[inside] / p["depth_j"][inside]
    assert np.median(relative) < 0.01
    assert np.percentile(relative, 95) < 0.02
    np.testing.assert_array_equal(points[:, 2:3].numpy(), warped.numpy())


def test_depth_warping_region_excludes_pixels_leaving_frame_k(rendered_pair: dict) -> None:
    p = rendered_pair
    depth_j, depth_k, mask, K, T = as_batch(
        p["depth_j"][None], p["depth_k"][None], p["mask"][None], p["K"], p["T_k_from_j"]
    )
    _, _, valid = DepthWarping()(depth_j, depth_k, mask, K, T)
    points_k = backproject(p["depth_j"], p["K"]) @ p["T_k_from_j"][:3, :3].T
    points_k += p["T_k_from_j"][:3, 3]
    uv = points_k[..., :2] / points_k[..., 2:] @ p["K"][:2, :2].T + p["K"][:2, 2]
    pixel = np.rint(uv).astype(int)
    h, w = p["mask"].shape
    in_image = (pixel[..., 0] >= 0) & (pixel[..., 0] < w) & (pixel[..., 1] >= 0)
    in_image &= pixel[..., 1] < h
    in_fov = np.zeros_like(in_image)
    in_fov[in_image] = p["mask"][pixel[in_image][:, 1], pixel[in_image][:, 0]]
    valid = valid[0, 0].numpy() > 0
    assert not np.any(valid & ~p["mask"])
    assert not np.any(valid & ~in_fov)
    assert (valid == (in_fov & p["mask"])).mean() > 0.97


def test_depth_warping_of_a_fronto_parallel_plane_is_exact() -> None:
    height, width = 20, 24
    K = intrinsics(height, width)
    depth = np.full((height, width), 7.0)
    T = make_pose(np.eye(3), [0.4, -0.3, 0.0])
    warped, _, valid = DepthWarping()(
        *as_batch(depth[None], depth[None], np.ones((1, height, width)), K, T)
    )
    inside = valid[0, 0].numpy() > 0
    assert inside.mean() > 0.7
    np.testing.assert_allclose(warped[0, 0].numpy()[inside], 7.0, rtol=1e-12)


@pytest.mark.parametrize("min_relative_depth", [None, 0.5])
def test_depth_scaling_recovers_a_global_scale(min_relative_depth: float | None) -> None:
    rng = np.random.default_rng(2)
    true_depth = rng.uniform(1.0, 4.0, size=(2, 1, 10, 12))
    has_point = rng.random(true_depth.shape) < 0.2
    sparse_depth = np.where(has_point, true_depth, 0.0)
    soft_mask = np.where(has_point, rng.uniform(0.2, 1.0, true_depth.shape), 0.0)
    scale = np.array([0.01, 250.0]).reshape(2, 1, 1, 1)
    layer = DepthScaling(epsilon=0.0, min_relative_depth=min_relative_depth)
    scaled = layer(*(torch.tensor(a) for a in (true_depth / scale, sparse_depth, soft_mask)))
    np.testing.assert_allclose(scaled.numpy(), true_depth, rtol=1e-12)


def test_depth_scaling_filter_ignores_shallow_points() -> None:
    prediction = torch.ones(1, 1, 1, 4, dtype=torch.float64)
    sparse = torch.tensor([[[[0.1, 2.0, 2.0, 2.0]]]], dtype=torch.float64)
    mask = torch.ones_like(sparse)
    mean = sparse.mean()
    assert 0.1 < 0.5 * mean
    filtered = DepthScaling(0.0, 0.5).scale(prediction, sparse, mask)
    plain = DepthScaling(0.0).scale(prediction, sparse, mask)
    assert filtered.item() == pytest.approx(2.0)
    assert plain.item() == pytest.approx(sparse.mean().item())


def small_inputs(seed: int = 3) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    h, w = 5, 6
    K = intrinsics(h, w)
    T = make_pose(random_rotation(rng, 0.05), [0.2, 0.1, 0.05])
    return {
        "depth_j": torch.tensor(rng.uniform(4, 5, (1, 1, h, w)), requires_grad=True),
        "depth_k": torch.tensor(rng.uniform(4, 5, (1, 1, h, w)), requires_grad=True),
        "mask": torch.ones(1, 1, h, w, dtype=torch.float64),
        "K": torch.tensor(K)[None],
        "T": torch.tensor(T)[None],
        "sparse": torch.tensor(np.where(rng.random((1, 1, h, w)) < 0.4, 4.5, 0.0)),
    }


def test_layers_pass_gradcheck() -> None:
    x = small_inputs()
    scaling = DepthScaling()
    assert torch.autograd.gradcheck(
        lambda d: scaling(d, x["sparse"], (x["sparse"] > 0).double()), (x["depth_j"],)
    )
    flow = FlowFromDepth()
    assert torch.autograd.gradcheck(lambda d: flow(d, x["K"], x["T"]), (x["depth_j"],))
    warping = DepthWarping()
    assert torch.autograd.gradcheck(
        lambda dj, dk: warping(dj, dk, x["mask"], x["K"], x["T"])[1],
        (x["depth_j"], x["depth_k"]),
    )


def test_backproject_depth_matches_numpy() -> None:
    rng = np.random.default_rng(4)
    depth = rng.uniform(1, 2, (7, 9))
    K = intrinsics(7, 9)
    points = backproject_depth(*as_batch(depth[None], K))
    expected = backproject(depth, K)
    np.testing.assert_allclose(points[0].numpy().transpose(1, 2, 0), expected, atol=1e-12)


def test_depth_warping_identity_pose_returns_the_depth() -> None:
    rng = np.random.default_rng(5)
    depth = rng.uniform(1, 2, (1, 8, 10))
    K = intrinsics(8, 10)
    warped, _, valid = DepthWarping()(
        *as_batch(depth, depth, np.ones((1, 8, 10)), K, invert(np.eye(4)))
    )
    assert valid.min() == 1
    np.testing.assert_allclose(warped[0].numpy(), depth, rtol=1e-12)
