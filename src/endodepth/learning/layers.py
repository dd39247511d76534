"""The paper's differentiable custom layers: Depth Scaling, Flow from Depth, Depth Warping.

Conventions: pixels as in OpenCV (the centre of the top-left pixel is (0, 0), u right, v down),
z-depth, ``T_k_from_j`` maps points of camera j to camera k (paper: T^k_j = (R^k_j, t^k_j)),
flows normalised by (W, H) (eq. 8). All layers are batched and work in the input's dtype.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "DepthScaling",
    "DepthWarping",
    "FlowFromDepth",
    "backproject_depth",
    "homogeneous_pixel_grid",
    "project_depth",
    "sampling_grid",
]


def _check(name: str, tensor: torch.Tensor, shape: tuple[int | None, ...]) -> None:
    ok = tensor.ndim == len(shape) and all(
        s is None or s == t for s, t in zip(shape, tensor.shape, strict=True)
    )
    if not ok:
        expected = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {expected}, got {tuple(tensor.shape)}")


def homogeneous_pixel_grid(height: int, width: int, like: torch.Tensor) -> torch.Tensor:
    """Homogeneous pixel centres ``(3, H * W)`` (rows U, V, 1), U, V as in eq. 7."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=like.dtype, device=like.device),
        torch.arange(width, dtype=like.dtype, device=like.device),
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)])


def backproject_depth(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Camera-frame points ``(B, 3, H, W)`` of ``depth: (B, 1, H, W)`` with ``K: (B, 3, 3)``."""
    b, _, h, w = depth.shape
    _check("K", K, (b, 3, 3))
    rays = torch.linalg.inv(K) @ homogeneous_pixel_grid(h, w, depth)  # Bx3xHW
    return (depth.reshape(b, 1, h * w) * rays).reshape(b, 3, h, w)


def project_depth(
    depth_j: torch.Tensor, K: torch.Tensor, T_k_from_j: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each pixel of frame j lands in frame k (eq. 7), and at which z-depth.

    Args:
        depth_j: ``(B, 1, H, W)`` z-depth of frame j.
        K: ``(B, 3, 3)`` intrinsics.
        T_k_from_j: ``(B, 4, 4)`` pose mapping camera j to camera k.

    Returns:
        ``uv_k: (B, 2, H, W)`` pixel coordinates (U_k, V_k) in frame k and
        ``z_k: (B, 1, H, W)`` the z-depth of the back-projected point in camera k.

    With ``A = K R K^-1`` and ``B = K t`` (``R, t`` of ``T_k_from_j``), the homogeneous
    projection is ``Z_j A [U, V, 1]^T + B``. (The paper writes ``B = -K t``; with ``T_k_from_j``
    mapping points from j to k the sign is +.)
    """
    b, _, h, w = depth_j.shape
    _check("depth_j", depth_j, (b, 1, h, w))
    _check("K", K, (b, 3, 3))
    _check("T_k_from_j", T_k_from_j, (b, 4, 4))
    grid = homogeneous_pixel_grid(h, w, depth_j)
    A = K @ T_k_from_j[:, :3, :3] @ torch.linalg.inv(K)
    B = K @ T_k_from_j[:, :3, 3:]
    homogeneous = depth_j.reshape(b, 1, h * w) * (A @ grid) + B  # Bx3xHW
    z_k = homogeneous[:, 2:3]
    uv_k = homogeneous[:, :2] / z_k
    return uv_k.reshape(b, 2, h, w), z_k.reshape(b, 1, h, w)


def sampling_grid(uv: torch.Tensor) -> torch.Tensor:
    """``grid_sample`` grid ``(B, H, W, 2)`` of pixel coordinates ``uv: (B, 2, H, W)``
    (``align_corners=True``: pixel centres at -1 and 1); non-finite pixels fall outside."""
    h, w = uv.shape[-2:]
    size = torch.tensor([w - 1, h - 1], dtype=uv.dtype, device=uv.device)
    grid = 2.0 * uv.permute(0, 2, 3, 1) / size - 1.0
    return grid.nan_to_num(nan=-2.0, posinf=-2.0, neginf=-2.0)


class DepthScaling(nn.Module):
    """Depth Scaling Layer (eq. 6): match the prediction's scale to the sparse SfM depth.

    ``Z_j = (sum(M_j Z^s_j / (Z'_j + eps)) / sum(M_j)) Z'_j``; the gradient flows through the
    scale. With ``min_relative_depth`` (the authors' code: 0.5) only sparse points deeper than
    that fraction of the frame's mean sparse depth take part in the scale.

    Args (forward):
        depth: ``(B, 1, H, W)`` prediction Z'_j.
        sparse_depth: ``(B, 1, H, W)`` Z^s_j, 0 where no point projects.
        soft_mask: ``(B, 1, H, W)`` M_j, 0 where no point projects.

    Returns:
        ``(B, 1, H, W)`` scaled depth Z_j. A frame without sparse points gets scale 0.
    """

    def __init__(self, epsilon: float = 1e-8, min_relative_depth: float | None = None) -> None:
        super().__init__()
        self.epsilon = epsilon
        self.min_relative_depth = min_relative_depth

    def scale(
        self, depth: torch.Tensor, sparse_depth: torch.Tensor, soft_mask: torch.Tensor
    ) -> torch.Tensor:
        """The per-frame scale factor ``(B, 1, 1, 1)`` of eq. 6."""
        _check("depth", depth, (None, 1, None, None))
        _check("sparse_depth", sparse_depth, tuple(depth.shape))
        _check("soft_mask", soft_mask, tuple(depth.shape))
        weight = soft_mask
        if self.min_relative_depth is not None:
            valid = (sparse_depth > 0).to(depth.dtype)
            mean = (sparse_depth * valid).sum((1, 2, 3), keepdim=True) / valid.sum(
                (1, 2, 3), keepdim=True
            ).clamp_min(1.0)
            weight = weight * (sparse_depth > self.min_relative_depth * mean).to(depth.dtype)
        ratio = weight * sparse_depth / (depth + self.epsilon)
        total = weight.sum((1, 2, 3), keepdim=True)
        return ratio.sum((1, 2, 3), keepdim=True) / total.clamp_min(self.epsilon)

    def forward(
        self, depth: torch.Tensor, sparse_depth: torch.Tensor, soft_mask: torch.Tensor
    ) -> torch.Tensor:
        return self.scale(depth, sparse_depth, soft_mask) * depth


class FlowFromDepth(nn.Module):
    """Flow from Depth Layer (eqs. 7-8): dense flow ``F_{j,k}`` from the scaled depth of frame j.

    Args (forward):
        depth_j: ``(B, 1, H, W)`` scaled depth Z_j.
        K: ``(B, 3, 3)`` intrinsics.
        T_k_from_j: ``(B, 4, 4)``.

    Returns:
        ``(B, 2, H, W)`` flow ``((U_k - U) / W, (V_k - V) / H)``.
    """

    def forward(
        self, depth_j: torch.Tensor, K: torch.Tensor, T_k_from_j: torch.Tensor
    ) -> torch.Tensor:
        uv_k, _ = project_depth(depth_j, K, T_k_from_j)
        h, w = depth_j.shape[-2:]
        grid = homogeneous_pixel_grid(h, w, depth_j)[:2].reshape(1, 2, h, w)
        size = torch.tensor([w, h], dtype=depth_j.dtype, device=depth_j.device).reshape(1, 2, 1, 1)
        return (uv_k - grid) / size


class DepthWarping(nn.Module):
    """Depth Warping Layer (eq. 9 and the bilinear sampler): depth of frame k seen from frame j.

    Each pixel of frame j is sent to frame k with its own depth Z_j (eq. 7); there the map
    ``Z~_k`` (eq. 9: the points of frame k expressed in camera j) is sampled bilinearly with
    ``grid_sample(align_corners=True)``, which puts pixel centres at integer coordinates as the
    OpenCV convention does; border padding, so that samples in the outer half pixel do not blend
    with zeros. The result is ``Z^v_{k,j}`` (the paper's check-Z) and the points
    ``P_{k,j}: (B, 3, H, W)`` (the 3D version used by the code's consistency loss).

    The valid region ``W_{j,k}`` is where frame j's field of view holds, the sample falls inside
    frame k's field of view (the bilinearly sampled mask is at least ``mask_threshold``, as in
    the authors' code) and both z-depths are positive. There is no occlusion test.

    Args (forward):
        depth_j: ``(B, 1, H, W)`` scaled depth Z_j.
        depth_k: ``(B, 1, H, W)`` scaled depth Z_k.
        fov_mask: ``(B, 1, H, W)`` field-of-view mask (1 valid, 0 outside) of both frames.
        K: ``(B, 3, 3)`` intrinsics.
        T_k_from_j: ``(B, 4, 4)``.

    Returns:
        ``warped_depth: (B, 1, H, W)``, ``warped_points: (B, 3, H, W)`` in camera j and
        ``valid: (B, 1, H, W)`` the region W_{j,k} (0/1, no gradient).
    """

    def __init__(self, mask_threshold: float = 0.9) -> None:
        super().__init__()
        self.mask_threshold = mask_threshold

    def forward(
        self,
        depth_j: torch.Tensor,
        depth_k: torch.Tensor,
        fov_mask: torch.Tensor,
        K: torch.Tensor,
        T_k_from_j: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, _, h, w = depth_j.shape
        _check("depth_k", depth_k, (b, 1, h, w))
        _check("fov_mask", fov_mask, (b, 1, h, w))
        uv_k, z_k = project_depth(depth_j, K, T_k_from_j)
        T_j_from_k = torch.linalg.inv(T_k_from_j)
        points_k = backproject_depth(depth_k, K).reshape(b, 3, h * w)
        points_k_in_j = T_j_from_k[:, :3, :3] @ points_k + T_j_from_k[:, :3, 3:]
        points_k_in_j = points_k_in_j.reshape(b, 3, h, w)  # eq. 9: z-channel is Z~_k
        grid = sampling_grid(uv_k)
        warped_points = F.grid_sample(
            points_k_in_j, grid, mode="bilinear", padding_mode="border", align_corners=True
        )
        warped_mask = F.grid_sample(
            fov_mask.to(grid.dtype), grid, mode="bilinear", padding_mode="zeros", align_corners=True
        )
        warped_depth = warped_points[:, 2:3]
        valid = (
            (fov_mask > 0.5)
            & (warped_mask >= self.mask_threshold)
            & (z_k > 0)
            & (depth_j > 0)
            & (warped_depth > 0)
        )
        return warped_depth, warped_points, valid.to(depth_j.dtype).detach()
