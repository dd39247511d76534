"""The pose network of the photometric baselines (Zhou et al. 2017, Yin et al. 2018).

A few strided convolutions on the concatenated pair (as SfMLearner's PoseNet), averaged over
the image to six numbers: an axis-angle rotation and a translation, both scaled by 0.01 so that
training starts near the identity. :func:`pose_matrix` turns them into ``T_k_from_j``, the
pose that maps points of camera j to camera k, the convention of
:mod:`endodepth.learning.layers`.
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from torch import nn

__all__ = ["PoseNet", "pose_matrix"]

CHANNELS = (16, 32, 64, 128, 256, 256)
KERNELS = (7, 5, 3, 3, 3, 3)
OUTPUT_SCALE = 0.01


def pose_matrix(pose: torch.Tensor) -> torch.Tensor:
    """``(B, 6)`` (axis-angle rotation in radians, translation) -> ``(B, 4, 4)`` rigid pose."""
    b = pose.shape[0]
    matrix = torch.eye(4, dtype=pose.dtype, device=pose.device).repeat(b, 1, 1)
    matrix[:, :3, :3] = axis_angle_to_rotation_matrix(pose[:, :3])
    matrix[:, :3, 3] = pose[:, 3:]
    return matrix


class PoseNet(nn.Module):
    """Relative pose of a frame pair.

    Args (forward):
        image_j, image_k: ``(B, 3, H, W)`` network inputs in [-1, 1].

    Returns:
        ``(B, 4, 4)`` ``T_k_from_j``.
    """

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        inputs = 6
        for channels, kernel in zip(CHANNELS, KERNELS, strict=True):
            layers += [nn.Conv2d(inputs, channels, kernel, 2, kernel // 2), nn.ReLU(inplace=True)]
            inputs = channels
        self.encoder = nn.Sequential(*layers)
        self.head = nn.Conv2d(inputs, 6, 1)

    def forward(self, image_j: torch.Tensor, image_k: torch.Tensor) -> torch.Tensor:
        features = self.encoder(torch.cat([image_j, image_k], dim=1))
        pose = OUTPUT_SCALE * self.head(features).mean((2, 3))
        return pose_matrix(pose.float())
