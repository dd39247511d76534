"""The photometric baselines' losses and pose network, against a rendered pair (float64 numpy).

A textured plane is rendered analytically by two cameras: the photometric loss is near zero at
the true pose and grows with a wrong one, a free pose recovers the true one through the loss,
SSIM matches a float64 reference, the smoothness loss ignores the depth's scale.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from endodepth.learning.photometric import PhotometricLoss, photometric_error
from endodepth.learning.pose_net import PoseNet, pose_matrix
from endodepth.learning.smoothness import SmoothnessLoss

H, W = 48, 64
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
NORMAL = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
OFFSET = 10.0  # the plane n . X = OFFSET in camera j
ROTATION = cv2.Rodrigues(np.radians([0.6, -0.8, 0.5]))[0]
TRANSLATION = np.array([0.3, -0.2, 0.5])


def texture(points: np.ndarray) -> np.ndarray:
    """Smooth colour of plane points ``(..., 3)`` in camera j: ``(..., 3)`` in [0, 1]."""
    x, y = points[..., 0], points[..., 1]
    phases = np.array([0.0, 1.0, 2.0])
    return 0.5 + 0.2 * np.sin(1.7 * x[..., None] + phases) * np.cos(1.3 * y[..., None] - phases)


def rays() -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(float)
    return np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T


def render_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``image_j, image_k: (H, W, 3)`` and the z-depth of frame j ``(H, W)``."""
    r = rays()
    depth_j = OFFSET / (r @ NORMAL)
    image_j = texture(depth_j[..., None] * r)
    centre = -ROTATION.T @ TRANSLATION  # camera k in camera j
    directions = r @ ROTATION  # rows R^T r_k
    s = (OFFSET - NORMAL @ centre) / (directions @ NORMAL)
    image_k = texture(centre + s[..., None] * directions)
    return image_j, image_k, depth_j


def tensors(pose: np.ndarray) -> dict[str, torch.Tensor]:
    image_j, image_k, depth_j = render_pair()
    chw = lambda a: torch.tensor(a, dtype=torch.float32).permute(2, 0, 1)[None]  # noqa: E731
    return {
        "target_j": chw(image_j),
        "image_k": chw(image_k),
        "fov_mask": torch.ones(1, 1, H, W),
        "depth_j": torch.tensor(depth_j, dtype=torch.float32)[None, None],
        "K": torch.tensor(K, dtype=torch.float32)[None],
        "T_k_from_j": torch.tensor(pose, dtype=torch.float32)[None],
    }


def true_pose(translation_error: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = ROTATION, TRANSLATION + np.array(translation_error)
    return pose


@pytest.mark.parametrize("ssim_weight", [0.0, 0.85])
def test_photometric_loss_is_near_zero_at_the_true_pose_and_grows_with_a_wrong_one(ssim_weight):
    loss = PhotometricLoss(ssim_weight)
    at_truth = loss(**tensors(true_pose())).item()
    slightly = loss(**tensors(true_pose((0.3, 0.0, 0.0)))).item()
    wrong = loss(**tensors(true_pose((1.0, 0.0, 0.0)))).item()
    assert at_truth < 0.005
    assert at_truth * 3 < slightly < wrong


def test_a_free_pose_recovers_the_true_one_through_the_loss():
    """``pose_matrix`` gives T_k_from_j in the convention of the warping layers."""
    batch = tensors(np.eye(4))
    batch.pop("T_k_from_j")
    pose = torch.zeros(1, 6, requires_grad=True)
    optimizer = torch.optim.Adam([pose], lr=0.01)
    loss = PhotometricLoss(0.0)
    for _ in range(300):
        optimizer.zero_grad()
        loss(**batch, T_k_from_j=pose_matrix(pose)).backward()
        optimizer.step()
    found = pose_matrix(pose.detach().double())[0].numpy()
    assert np.abs(found[:3, 3] - TRANSLATION).max() < 0.05
    angle = np.degrees(np.linalg.norm(cv2.Rodrigues(found[:3, :3] @ ROTATION.T)[0]))
    assert angle < 0.2


def test_pose_matrix_is_rodrigues_and_the_pose_network_starts_near_the_identity():
    vector = torch.tensor([[0.1, -0.2, 0.3, 1.0, 2.0, 3.0]], dtype=torch.float64)
    matrix = pose_matrix(vector)[0].numpy()
    np.testing.assert_allclose(matrix[:3, :3], cv2.Rodrigues(vector[0, :3].numpy())[0], atol=1e-12)
    np.testing.assert_allclose(matrix[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(matrix[3], [0, 0, 0, 1])
    torch.manual_seed(0)
    images = torch.rand(2, 3, H, W) * 2 - 1
    T = PoseNet()(images[:1], images[1:])
    assert T.shape == (1, 4, 4)
    assert torch.allclose(T, torch.eye(4)[None], atol=0.05)


def ssim_reference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """SSIM of 2D float64 images with a 3x3 Gaussian window (sigma 1.5), interior pixels."""
    g = cv2.getGaussianKernel(3, 1.5)
    window = g @ g.T

    def filt(a: np.ndarray) -> np.ndarray:
        return cv2.filter2D(a, cv2.CV_64F, window, borderType=cv2.BORDER_REFLECT)

    mx, my = filt(x), filt(y)
    vx, vy, cxy = filt(x * x) - mx**2, filt(y * y) - my**2, filt(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    ssim = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    return ssim[1:-1, 1:-1]


def test_the_ssim_term_matches_a_float64_reference():
    rng = np.random.default_rng(0)
    x, y = rng.random((H, W)), rng.random((H, W))
    as_tensor = lambda a: torch.tensor(a, dtype=torch.float64)[None, None]  # noqa: E731
    error = photometric_error(as_tensor(x), as_tensor(y), ssim_weight=1.0)[0, 0].numpy()
    np.testing.assert_allclose(error[1:-1, 1:-1], (1 - ssim_reference(x, y)) / 2, atol=1e-6)
    same = photometric_error(as_tensor(x), as_tensor(x), ssim_weight=0.85)
    assert same.abs().max() < 1e-6


def test_auto_mask_drops_pixels_that_the_unwarped_frame_already_explains():
    batch = tensors(true_pose())
    batch["image_k"] = batch["target_j"].clone()  # a static camera: nothing to learn
    wrong = torch.tensor(true_pose((1.0, 0.0, 0.0)), dtype=torch.float32)[None]
    batch["T_k_from_j"] = wrong
    assert PhotometricLoss(0.0, auto_mask=False)(**batch).item() > 0.01
    assert PhotometricLoss(0.0, auto_mask=True)(**batch).item() == 0.0


@pytest.mark.parametrize("ssim_weight", [0.0, 0.85])
def test_minimum_reprojection_scores_each_pixel_by_the_source_that_sees_it(ssim_weight):
    """Two copies of frame k, each with a different half hidden (an occluder): each alone
    scores the hidden half, their per-pixel minimum (monodepth2, eq. 4) does not."""
    batch = tensors(true_pose())
    left, right = batch["image_k"].clone(), batch["image_k"].clone()
    left[..., : W // 2] = 0.0
    right[..., W // 2 :] = 1.0
    pose, loss = batch["T_k_from_j"], PhotometricLoss(ssim_weight)
    rest = {k: batch[k] for k in ("target_j", "fov_mask", "depth_j", "K")}
    each = [loss(**rest, image_k=image, T_k_from_j=pose).item() for image in (left, right)]
    both = loss.minimum(
        rest["target_j"], [left, right], rest["fov_mask"], rest["depth_j"], rest["K"], [pose] * 2
    ).item()
    # What is left is the seam, where a window or a bilinear sample reaches both halves.
    assert min(each) > 0.05 and both < min(each) / 5


def test_a_source_that_sees_nothing_leaves_the_other_alone():
    batch = tensors(true_pose())
    behind = torch.tensor(true_pose((0.0, 0.0, -100.0)), dtype=torch.float32)[None]
    loss = PhotometricLoss(0.85, auto_mask=True)
    single = loss(**batch).item()
    sources = [batch["image_k"], batch["image_k"]]
    poses = [batch["T_k_from_j"], behind]
    args = [batch[k] for k in ("target_j",)] + [sources, batch["fov_mask"], batch["depth_j"]]
    both = loss.minimum(*args, batch["K"], poses).item()
    assert both == pytest.approx(single, rel=1e-6)


@pytest.mark.parametrize("form", ["edge_aware", "second_order"])
def test_smoothness_ignores_the_depth_scale_and_is_zero_for_constant_depth(form):
    _, _, depth = render_pair()
    image = torch.rand(1, 3, H, W)
    mask = torch.ones(1, 1, H, W)
    depth = torch.tensor(depth, dtype=torch.float64)[None, None]
    loss = SmoothnessLoss(form)
    rough = depth * (1 + 0.2 * torch.rand_like(depth))
    assert loss(rough, image, mask).item() == pytest.approx(loss(5 * rough, image, mask).item())
    assert loss(torch.full_like(depth, 3.0), image, mask).item() == pytest.approx(0.0, abs=1e-12)
    assert loss(rough, image, mask).item() > 10 * loss(depth, image, mask).item()


def test_edge_aware_smoothness_forgives_depth_edges_at_image_edges():
    depth = torch.ones(1, 1, H, W)
    depth[..., W // 2 :] = 2.0
    flat, edge = torch.zeros(1, 3, H, W), torch.zeros(1, 3, H, W)
    edge[..., W // 2 :] = 1.0
    mask = torch.ones(1, 1, H, W)
    loss = SmoothnessLoss("edge_aware")
    assert loss(depth, edge, mask).item() < 0.5 * loss(depth, flat, mask).item()
