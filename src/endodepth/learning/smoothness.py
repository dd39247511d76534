"""Depth smoothness of the photometric baselines, on mean-normalised inverse depth.

``second_order`` (Zhou et al. 2017): the L1 norm of the second derivatives of the disparity.
``edge_aware`` (Yin et al. 2018; monodepth2, eq. 3): first derivatives weighted by
``exp(-|dI|)``, so depth may change where the image does. Disparity is divided by its mean
over the field of view (monodepth2), so the loss cannot shrink by scaling the depth. Only
differences of two pixels both inside the field of view count.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

__all__ = ["SmoothnessLoss"]


def _dx(x: torch.Tensor) -> torch.Tensor:
    return x[..., :, 1:] - x[..., :, :-1]


def _dy(x: torch.Tensor) -> torch.Tensor:
    return x[..., 1:, :] - x[..., :-1, :]


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (values * mask).sum((1, 2, 3)) / mask.sum((1, 2, 3)).clamp_min(1.0)


class SmoothnessLoss(nn.Module):
    """Smoothness of ``depth: (B, 1, H, W)`` given ``image: (B, 3, H, W)`` in [0, 1] and
    ``fov_mask: (B, 1, H, W)``: ``(B,)``."""

    def __init__(self, form: Literal["second_order", "edge_aware"] = "edge_aware") -> None:
        super().__init__()
        if form not in ("second_order", "edge_aware"):
            raise ValueError(f"smoothness must be 'second_order' or 'edge_aware', got {form!r}")
        self.form = form

    def forward(
        self, depth: torch.Tensor, image: torch.Tensor, fov_mask: torch.Tensor
    ) -> torch.Tensor:
        mask = (fov_mask > 0.5).to(depth.dtype)
        disparity = 1.0 / depth.clamp_min(1e-6)
        mean = _masked_mean(disparity, mask).reshape(-1, 1, 1, 1)
        disparity = disparity / mean.clamp_min(1e-12)
        mask_x, mask_y = mask[..., :, 1:] * mask[..., :, :-1], mask[..., 1:, :] * mask[..., :-1, :]
        if self.form == "edge_aware":
            weight_x = torch.exp(-_dx(image).abs().mean(1, keepdim=True))
            weight_y = torch.exp(-_dy(image).abs().mean(1, keepdim=True))
            return _masked_mean(_dx(disparity).abs() * weight_x, mask_x) + _masked_mean(
                _dy(disparity).abs() * weight_y, mask_y
            )
        mask_xx = mask_x[..., :, 1:] * mask_x[..., :, :-1]
        mask_yy = mask_y[..., 1:, :] * mask_y[..., :-1, :]
        return _masked_mean(_dx(_dx(disparity)).abs(), mask_xx) + _masked_mean(
            _dy(_dy(disparity)).abs(), mask_yy
        )
