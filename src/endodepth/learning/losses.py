"""The paper's losses: Sparse Flow Loss (eq. 10), Depth Consistency Loss (eq. 11), eq. 12.

Every loss returns one value per pair, ``(B,)``; the training loop averages over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

__all__ = [
    "DepthConsistencyLoss",
    "LambdaSchedule",
    "SparseFlowLoss",
    "depth_consistency",
    "overall_loss",
    "points_consistency",
    "sparse_flow",
]


def sparse_flow(
    flow: torch.Tensor, sparse_flow_map: torch.Tensor, soft_mask: torch.Tensor, epsilon: float
) -> torch.Tensor:
    """One direction of eq. 10: ``sum(M |F^s - F|) / sum(M)``.

    Args:
        flow: ``(B, 2, H, W)`` dense flow F_{j,k} (eq. 8).
        sparse_flow_map: ``(B, 2, H, W)`` F^s_{j,k} (eq. 4).
        soft_mask: ``(B, 1, H, W)`` M_j (eq. 5).
        epsilon: guards the division for a frame without points.

    Returns:
        ``(B,)``; ``|.|`` is the L1 norm over the two flow components.
    """
    error = (soft_mask * (sparse_flow_map - flow).abs()).sum((1, 2, 3))
    return error / soft_mask.sum((1, 2, 3)).clamp_min(epsilon)


class SparseFlowLoss(nn.Module):
    """Sparse Flow Loss (eq. 10), the sum of both directions j->k and k->j: ``(B,)``.

    Args (forward): ``flow_jk, flow_kj, sparse_flow_jk, sparse_flow_kj: (B, 2, H, W)``,
    ``soft_mask_j, soft_mask_k: (B, 1, H, W)``.
    """

    def __init__(self, epsilon: float = 1e-8) -> None:
        super().__init__()
        self.epsilon = epsilon

    def forward(
        self,
        flow_jk: torch.Tensor,
        flow_kj: torch.Tensor,
        sparse_flow_jk: torch.Tensor,
        sparse_flow_kj: torch.Tensor,
        soft_mask_j: torch.Tensor,
        soft_mask_k: torch.Tensor,
    ) -> torch.Tensor:
        return sparse_flow(flow_jk, sparse_flow_jk, soft_mask_j, self.epsilon) + sparse_flow(
            flow_kj, sparse_flow_kj, soft_mask_k, self.epsilon
        )


def depth_consistency(
    depth: torch.Tensor, warped_depth: torch.Tensor, valid: torch.Tensor, epsilon: float
) -> torch.Tensor:
    """One direction of eq. 11: ``sum(W (Z_j - Zv)^2) / sum(W (Z_j^2 + Zv^2))``.

    Args:
        depth: ``(B, 1, H, W)`` scaled depth Z_j.
        warped_depth: ``(B, 1, H, W)`` depth of frame k warped into frame j (Zv_{k,j}).
        valid: ``(B, 1, H, W)`` the region W_{j,k}.

    Returns:
        ``(B,)``, in [0, 1]; 0 where the two depths agree.
    """
    warped_depth = warped_depth * valid
    error = (valid * (depth - warped_depth) ** 2).sum((1, 2, 3))
    norm = (valid * (depth**2 + warped_depth**2)).sum((1, 2, 3))
    return error / norm.clamp_min(epsilon)


def points_consistency(
    points: torch.Tensor, warped_points: torch.Tensor, valid: torch.Tensor, epsilon: float
) -> torch.Tensor:
    """The authors' code's consistency: L1 distance of 3D points over the summed depths.

    ``sum(W |P_j - Pv_{k,j}|_1) / sum(W (Z_j + Zv_{k,j}))``, with ``points, warped_points:
    (B, 3, H, W)`` in camera j (z-depth in channel 2) and ``valid: (B, 1, H, W)``. Returns ``(B,)``.
    """
    warped_points = warped_points * valid
    error = (valid * (points - warped_points).abs()).sum((1, 2, 3))
    norm = (valid * (points[:, 2:3] + warped_points[:, 2:3])).sum((1, 2, 3))
    return error / norm.clamp_min(epsilon)


class DepthConsistencyLoss(nn.Module):
    """Depth Consistency Loss (eq. 11), the sum of both directions: ``(B,)``.

    ``form="paper"`` is eq. 11 on z-depths; ``form="points_l1"`` the authors' code's L1 on
    back-projected 3D points (:func:`points_consistency`).

    Args (forward): for direction j (and likewise k) the scaled depth ``depth_j: (B, 1, H, W)``,
    its points ``points_j: (B, 3, H, W)``, the warped ``warped_points_kj: (B, 3, H, W)`` and
    ``valid_jk: (B, 1, H, W)`` from :class:`~endodepth.learning.layers.DepthWarping`.
    """

    def __init__(self, form: Literal["paper", "points_l1"] = "paper", epsilon: float = 1e-8):
        super().__init__()
        if form not in ("paper", "points_l1"):
            raise ValueError(f"consistency form must be 'paper' or 'points_l1', got {form!r}")
        self.form = form
        self.epsilon = epsilon

    def one_direction(
        self, points: torch.Tensor, warped_points: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        if self.form == "paper":
            return depth_consistency(points[:, 2:3], warped_points[:, 2:3], valid, self.epsilon)
        return points_consistency(points, warped_points, valid, self.epsilon)

    def forward(
        self,
        points_j: torch.Tensor,
        warped_points_kj: torch.Tensor,
        valid_jk: torch.Tensor,
        points_k: torch.Tensor,
        warped_points_jk: torch.Tensor,
        valid_kj: torch.Tensor,
    ) -> torch.Tensor:
        return self.one_direction(points_j, warped_points_kj, valid_jk) + self.one_direction(
            points_k, warped_points_jk, valid_kj
        )


@dataclass(frozen=True)
class LambdaSchedule:
    """Loss weights of eq. 12: lambda_1 fixed, lambda_2 switched after ``switch_epoch`` epochs.

    Paper: lambda_1 = 20; lambda_2 = 0.1 for the first 20 epochs, 5 for the rest.
    Epochs count from 0.
    """

    lambda_1: float = 20.0
    lambda_2_before: float = 0.1
    lambda_2_after: float = 5.0
    switch_epoch: int = 20

    def lambda_2(self, epoch: int) -> float:
        return self.lambda_2_before if epoch < self.switch_epoch else self.lambda_2_after


def overall_loss(
    flow_loss: torch.Tensor, consistency_loss: torch.Tensor, lambda_1: float, lambda_2: float
) -> torch.Tensor:
    """Overall loss (eq. 12): ``lambda_1 L_flow + lambda_2 L_consist``; the training loop
    weighs the photometric objective's two terms the same way."""
    return lambda_1 * flow_loss + lambda_2 * consistency_loss
