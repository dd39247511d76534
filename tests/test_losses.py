"""The losses: zero at the true depth and poses, growing with perturbation, differentiable."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from endodepth.geometry import backproject, make_pose, project, relative_pose, transform
from endodepth.learning.layers import DepthScaling, DepthWarping, FlowFromDepth, backproject_depth
from endodepth.learning.losses import (
    DepthConsistencyLoss,
    LambdaSchedule,
    SparseFlowLoss,
    overall_loss,
)
from endodepth.synthetic.render import pinhole_depth
from endodepth.synthetic.surface_scene import circular_mask, intrinsics, look_down, surface_mesh

HEIGHT, WIDTH = 48, 64


@pytest.fixture(scope="module")
def scene_pair() -> dict[str, torch.Tensor]:
    """Rendered true depths of two frames, sparse maps built with numpy from the same truth."""
    rng = np.random.default_rng(7)
    K = intrinsics(HEIGHT, WIDTH)
    cam_j = look_down(np.zeros(3), 0.0, (0.05, 0.0))
    cam_k = look_down(np.array([4.0, -2.0, 1.0]), 0.1, (0.0, 0.06))
    scene = surface_mesh()
    depth = {n: pinhole_depth(scene, K, c, HEIGHT, WIDTH) for n, c in (("j", cam_j), ("k", cam_k))}
    T = {"jk": relative_pose(cam_j, cam_k), "kj": relative_pose(cam_k, cam_j)}
    mask = circular_mask(HEIGHT, WIDTH)
    out = {"K": K, "T_k_from_j": T["jk"], "T_j_from_k": T["kj"], "fov_mask": mask[None]}
    for a, b, pose in (("j", "k", T["jk"]), ("k", "j", T["kj"])):
        chosen = mask & (rng.random(mask.shape) < 0.05)
        points = backproject(depth[a], K)[chosen]
        uv_b, _ = project(transform(pose, points), K)
        v, u = np.nonzero(chosen)
        flow = np.zeros((2, HEIGHT, WIDTH))
        flow[:, v, u] = ((uv_b - np.stack([u, v], 1)) / [WIDTH, HEIGHT]).T
        out[f"depth_{a}"] = depth[a][None]
        out[f"sparse_depth_{a}"] = np.where(chosen, depth[a], 0.0)[None]
        out[f"soft_mask_{a}"] = np.where(chosen, rng.uniform(0.3, 1.0, mask.shape), 0.0)[None]
        out[f"sparse_flow_{a}{b}"] = flow
    return {name: torch.tensor(value, dtype=torch.float64)[None] for name, value in out.items()}


def losses(p: dict[str, torch.Tensor], depth_j, depth_k, form: str = "paper"):
    """SFL and DCL of the layers chain, prediction scaled by the Depth Scaling layer first."""
    scaling = DepthScaling(epsilon=0.0)
    depth_j = scaling(depth_j, p["sparse_depth_j"], p["soft_mask_j"])
    depth_k = scaling(depth_k, p["sparse_depth_k"], p["soft_mask_k"])
    flow = FlowFromDepth()
    sfl = SparseFlowLoss()(
        flow(depth_j, p["K"], p["T_k_from_j"]),
        flow(depth_k, p["K"], p["T_j_from_k"]),
        p["sparse_flow_jk"],
        p["sparse_flow_kj"],
        p["soft_mask_j"],
        p["soft_mask_k"],
    )
    warping = DepthWarping()
    _, warped_kj, valid_jk = warping(depth_j, depth_k, p["fov_mask"], p["K"], p["T_k_from_j"])
    _, warped_jk, valid_kj = warping(depth_k, depth_j, p["fov_mask"], p["K"], p["T_j_from_k"])
    dcl = DepthConsistencyLoss(form)(
        backproject_depth(depth_j, p["K"]),
        warped_kj,
        valid_jk,
        backproject_depth(depth_k, p["K"]),
        warped_jk,
        valid_kj,
    )
    return sfl, dcl


def smooth_perturbation(strength: float, seed: int) -> torch.Tensor:
    """A smooth non-uniform multiplicative error (a global scale would be removed by eq. 6)."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH] / WIDTH
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, 2)
    field = np.sin(6 * u + phase[0]) * np.cos(5 * v + phase[1])
    return torch.tensor(1.0 + strength * field)[None, None]


@pytest.mark.parametrize("form", ["paper", "points_l1"])
def test_losses_vanish_at_the_truth_and_grow_with_perturbation(scene_pair, form) -> None:
    p = scene_pair
    sfl, dcl = losses(p, p["depth_j"] * 3.7, p["depth_k"] * 0.2, form)
    assert sfl.item() < 1e-12
    assert dcl.item() < (1e-5 if form == "paper" else 2e-3)
    previous_sfl, previous_dcl = sfl.item(), dcl.item()
    for strength in [0.02, 0.05, 0.1, 0.2]:
        sfl, dcl = losses(
            p,
            p["depth_j"] * smooth_perturbation(strength, 1),
            p["depth_k"] * smooth_perturbation(strength, 2),
            form,
        )
        assert sfl.item() > previous_sfl
        assert dcl.item() > previous_dcl
        previous_sfl, previous_dcl = sfl.item(), dcl.item()
    assert previous_dcl > 50 * losses(p, p["depth_j"], p["depth_k"], form)[1].item()


def test_consistency_loss_of_a_fronto_parallel_plane_is_zero() -> None:
    K = torch.tensor(intrinsics(16, 20))[None]
    T = torch.tensor(make_pose(np.eye(3), [0.3, 0.2, 0.0]))[None]
    depth = torch.full((1, 1, 16, 20), 5.0, dtype=torch.float64)
    mask = torch.ones_like(depth)
    warping = DepthWarping()
    _, warped_kj, valid_jk = warping(depth, depth, mask, K, T)
    _, warped_jk, valid_kj = warping(depth, depth, mask, K, torch.linalg.inv(T))
    points = backproject_depth(depth, K)
    for form in ["paper", "points_l1"]:
        loss = DepthConsistencyLoss(form)(points, warped_kj, valid_jk, points, warped_jk, valid_kj)
        assert loss.item() < 1e-14


def test_sparse_flow_loss_is_the_masked_mean_l1() -> None:
    rng = np.random.default_rng(8)
    flow, target = rng.normal(size=(2, 1, 2, 4, 5))
    mask = np.where(rng.random((1, 1, 4, 5)) < 0.5, rng.random((1, 1, 4, 5)), 0.0)
    expected = (mask * np.abs(flow - target)).sum() / mask.sum()
    f, t, m = (torch.tensor(a) for a in (flow, target, mask))
    loss = SparseFlowLoss()(f, f, t, t, m, m)
    assert loss.item() == pytest.approx(2 * expected, rel=1e-12)


def test_losses_pass_gradcheck(scene_pair) -> None:
    p = {name: t[..., 20:26, 28:35] if t.ndim == 4 else t.clone() for name, t in scene_pair.items()}
    p["K"][:, 0, 2] -= 28
    p["K"][:, 1, 2] -= 20
    p["sparse_depth_j"][..., 1, 1] = p["depth_j"][..., 1, 1]
    p["soft_mask_j"][..., 1, 1] = 1.0
    p["sparse_depth_k"][..., 2, 2] = p["depth_k"][..., 2, 2]
    p["soft_mask_k"][..., 2, 2] = 1.0
    depth_j = (p["depth_j"] * 1.05).requires_grad_()
    depth_k = (p["depth_k"] * 0.97).requires_grad_()
    for form in ["paper", "points_l1"]:
        assert torch.autograd.gradcheck(
            lambda a, b, form=form: torch.stack(losses(p, a, b, form)), (depth_j, depth_k)
        )


def test_lambda_schedule_follows_the_paper() -> None:
    schedule = LambdaSchedule()
    assert schedule.lambda_1 == 20.0
    assert [schedule.lambda_2(e) for e in (0, 19, 20, 79)] == [0.1, 0.1, 5.0, 5.0]
    total = overall_loss(torch.tensor(2.0), torch.tensor(3.0), 20.0, schedule.lambda_2(25))
    assert total.item() == pytest.approx(20 * 2 + 5 * 3)
