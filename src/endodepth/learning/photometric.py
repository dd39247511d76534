"""The photometric warping loss of the baselines (Zhou et al. 2017; Yin et al. 2018; monodepth2).

Frame k is resampled into frame j with the depth of j and the pose ``T_k_from_j`` (view
synthesis, the inverse warp of SfMLearner, by the project's :func:`project_depth`); the loss
compares the synthesised image with frame j where both fields of view hold (the black region
outside the endoscope's view is left out, as the paper did for its comparison).

``ssim_weight`` alpha gives ``alpha (1 - SSIM) / 2 + (1 - alpha) |I_j - I~_j|`` per pixel
(Yin et al., eq. 3: alpha 0.85; SSIM of a 3x3 window, kornia); alpha 0 is Zhou et al.'s L1.
With ``auto_mask`` (monodepth2, eq. 5) a pixel counts only where the synthesised image is closer
to frame j than the source frame itself, unwarped, is: it drops pixels that move with the camera
or lack texture. With several source frames (:meth:`PhotometricLoss.minimum`, monodepth2's
minimum reprojection, eq. 4) each pixel takes its smallest error over the sources that see it,
so a pixel occluded or out of view in one source is scored by another; auto-masking then
compares with the smallest unwarped error.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from kornia.metrics import ssim
from torch import nn

from endodepth.learning.layers import project_depth, sampling_grid

__all__ = ["PhotometricLoss", "photometric_error", "synthesise_view"]


def synthesise_view(
    image_k: torch.Tensor,
    mask_k: torch.Tensor,
    depth_j: torch.Tensor,
    K: torch.Tensor,
    T_k_from_j: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frame k seen from camera j (bilinear, ``align_corners=True`` as the Depth Warping layer).

    Args:
        image_k: ``(B, C, H, W)``; mask_k: ``(B, 1, H, W)`` frame k's field of view.
        depth_j: ``(B, 1, H, W)``; K: ``(B, 3, 3)``; T_k_from_j: ``(B, 4, 4)``.

    Returns:
        ``(B, C, H, W)`` the synthesised image and ``(B, 1, H, W)`` where the sample lies in
        front of camera k and inside its field of view (mask sampled >= 0.99).
    """
    uv_k, z_k = project_depth(depth_j, K, T_k_from_j)
    grid = sampling_grid(uv_k)
    warped = F.grid_sample(image_k, grid, "bilinear", "border", align_corners=True)
    inside = F.grid_sample(mask_k, grid, "bilinear", "zeros", align_corners=True)
    return warped, ((inside >= 0.99) & (z_k > 0)).to(image_k.dtype)


def photometric_error(
    target: torch.Tensor, image: torch.Tensor, ssim_weight: float
) -> torch.Tensor:
    """Per-pixel ``alpha (1 - SSIM) / 2 + (1 - alpha) L1`` of images in [0, 1]: ``(B, 1, H, W)``."""
    error = (target - image).abs().mean(1, keepdim=True)
    if ssim_weight > 0:
        dissimilarity = (1.0 - ssim(target, image, 3)).mean(1, keepdim=True) / 2.0
        error = ssim_weight * dissimilarity + (1.0 - ssim_weight) * error
    return error


class PhotometricLoss(nn.Module):
    """Masked mean photometric error of frame j against frame k warped into j: ``(B,)``.

    Args (forward): ``target_j, image_k: (B, 3, H, W)`` in [0, 1] (not augmented), the field
    of view ``fov_mask: (B, 1, H, W)``, ``depth_j: (B, 1, H, W)``, ``K: (B, 3, 3)``,
    ``T_k_from_j: (B, 4, 4)``.
    """

    def __init__(self, ssim_weight: float = 0.85, auto_mask: bool = False) -> None:
        super().__init__()
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"photometric ssim_weight must be in [0, 1], got {ssim_weight}")
        self.ssim_weight = ssim_weight
        self.auto_mask = auto_mask

    def forward(
        self,
        target_j: torch.Tensor,
        image_k: torch.Tensor,
        fov_mask: torch.Tensor,
        depth_j: torch.Tensor,
        K: torch.Tensor,
        T_k_from_j: torch.Tensor,
    ) -> torch.Tensor:
        return self.minimum(target_j, [image_k], fov_mask, depth_j, K, [T_k_from_j])

    def minimum(
        self,
        target_j: torch.Tensor,
        sources: Sequence[torch.Tensor],
        fov_mask: torch.Tensor,
        depth_j: torch.Tensor,
        K: torch.Tensor,
        poses: Sequence[torch.Tensor],
    ) -> torch.Tensor:
        """The loss with several ``sources`` (each ``(B, 3, H, W)``, pose ``T_source_from_j``
        in ``poses``): per pixel the smallest error over the sources that see it (monodepth2,
        eq. 4). One source gives :meth:`forward`."""
        errors, seen = [], []
        for image, pose in zip(sources, poses, strict=True):
            warped, inside = synthesise_view(image, fov_mask, depth_j, K, pose)
            errors.append(photometric_error(target_j, warped, self.ssim_weight))
            seen.append(inside)
        error = torch.stack(errors)
        inside = torch.stack(seen)
        error, _ = torch.where(inside > 0, error, error.detach().max() + 1.0).min(0)
        weight = inside.amax(0) * (fov_mask > 0.5).to(error.dtype)
        if self.auto_mask:
            identity = torch.stack(
                [photometric_error(target_j, image, self.ssim_weight) for image in sources]
            ).amin(0)
            weight = weight * (error < identity).to(error.dtype).detach()
        return (weight * error).sum((1, 2, 3)) / weight.sum((1, 2, 3)).clamp_min(1.0)
