"""What a training step minimises: the paper's Siamese objective or a photometric baseline.

An objective takes a batch of pairs and returns two loss terms per pair, ``(B,)`` each, and
weighs them: the loss is ``w_1 a + w_2 b`` with ``(w_1, w_2) = weights(epoch)``; the
validation loss uses ``validation_weights()`` in every epoch so that epochs compare.

- :class:`SiameseLoss` (``objective: sparse_flow``): SFL and DCL, eq. 12 (Fig. 1).
- :class:`PhotometricObjective` (``objective: photometric``): the photometric warping loss and
  the smoothness loss, with a pose network for the pair (Zhou et al. 2017; Yin et al. 2018).

Both run the one depth network on both frames (shared weights) in one batch of ``2B``; the
layers and losses run in float32 whatever the network's autocast precision.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from endodepth.learning.layers import DepthScaling, DepthWarping, FlowFromDepth, backproject_depth
from endodepth.learning.losses import DepthConsistencyLoss, LambdaSchedule, SparseFlowLoss
from endodepth.learning.model import FCDenseNet
from endodepth.learning.photometric import PhotometricLoss
from endodepth.learning.pose_net import PoseNet
from endodepth.learning.smoothness import SmoothnessLoss
from endodepth.learning.training_options import TrainingOptions

__all__ = ["OBJECTIVES", "Objective", "PhotometricObjective", "SiameseLoss", "make_objective"]


def _depth(
    model: FCDenseNet, images: torch.Tensor, autocast: contextlib.AbstractContextManager
) -> torch.Tensor:
    """The network's depth ``(B, 1, H, W)`` in float32 of ``images: (B, 3, H, W)``."""
    if model.first_conv.weight.is_contiguous(memory_format=torch.channels_last):
        images = images.contiguous(memory_format=torch.channels_last)
    with autocast:
        depth = model(images)
    return depth.float().contiguous()


def _depths(
    model: FCDenseNet, batch: dict[str, torch.Tensor], autocast: contextlib.AbstractContextManager
) -> tuple[torch.Tensor, torch.Tensor]:
    """The network's depth of both frames, ``(B, 1, H, W)`` each, in one batch of ``2B``."""
    images = torch.cat([batch["image_j"], batch["image_k"]])
    depth_j, depth_k = _depth(model, images, autocast).chunk(2)
    return depth_j, depth_k


class SiameseLoss(nn.Module):
    """The paper's objective: Depth Scaling, Flow from Depth, Depth Warping, SFL + DCL (eq. 12).

    Terms ``("sfl", "dcl")``; weights ``(lambda_1, lambda_2(epoch))`` of :class:`LambdaSchedule`.
    """

    terms = ("sfl", "dcl")

    def __init__(self, model: FCDenseNet, options: TrainingOptions) -> None:
        super().__init__()
        self.model = model
        self.schedule = LambdaSchedule(
            options.lambda_1,
            options.lambda_2_before,
            options.lambda_2_after,
            options.lambda_2_switch_epoch,
        )
        self.scaling = DepthScaling(
            options.depth_scaling_epsilon, options.depth_scaling_min_relative_depth
        )
        self.flow = FlowFromDepth()
        self.warping = DepthWarping(options.warp_mask_threshold)
        self.flow_loss = SparseFlowLoss(options.depth_scaling_epsilon)
        self.consistency_loss = DepthConsistencyLoss(
            options.consistency, options.depth_scaling_epsilon
        )

    def weights(self, epoch: int) -> tuple[float, float]:
        return self.schedule.lambda_1, self.schedule.lambda_2(epoch)

    def validation_weights(self) -> tuple[float, float]:
        """The DCL weighed by ``lambda_2_after`` in every epoch."""
        return self.schedule.lambda_1, self.schedule.lambda_2_after

    def forward(
        self, batch: dict[str, torch.Tensor], autocast: contextlib.AbstractContextManager
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(flow_loss, consistency_loss)``, each ``(B,)``."""
        depth_j, depth_k = _depths(self.model, batch, autocast)
        K = batch["K"]
        T_k_from_j, T_j_from_k = batch["T_k_from_j"], batch["T_j_from_k"]
        depth_j = self.scaling(depth_j, batch["sparse_depth_j"], batch["soft_mask_j"])
        depth_k = self.scaling(depth_k, batch["sparse_depth_k"], batch["soft_mask_k"])
        sfl = self.flow_loss(
            self.flow(depth_j, K, T_k_from_j),
            self.flow(depth_k, K, T_j_from_k),
            batch["sparse_flow_jk"],
            batch["sparse_flow_kj"],
            batch["flow_mask_jk"],
            batch["flow_mask_kj"],
        )
        mask = batch["fov_mask"]
        _, warped_kj, valid_jk = self.warping(depth_j, depth_k, mask, K, T_k_from_j)
        _, warped_jk, valid_kj = self.warping(depth_k, depth_j, mask, K, T_j_from_k)
        dcl = self.consistency_loss(
            backproject_depth(depth_j, K),
            warped_kj,
            valid_jk,
            backproject_depth(depth_k, K),
            warped_jk,
            valid_kj,
        )
        return sfl, dcl


class PhotometricObjective(nn.Module):
    """A photometric self-supervised baseline: no SfM data, a pose network instead.

    Terms ``("photometric", "smoothness")``, both directions j -> k and k -> j summed; weights
    ``(1, smoothness_weight)``. The pose network predicts ``T_k_from_j``; the reverse direction
    uses its inverse. The loss compares the frames as recorded (``target_j``, ``target_k``:
    not augmented), while the networks see the augmented ones. With ``min_reprojection``
    (monodepth2) frame j is the target of two sources, k and ``l = 2j - k`` (the pair dataset's
    third frame), each pixel scored by the better one; the depth network then sees frame j
    only.
    """

    terms = ("photometric", "smoothness")

    def __init__(self, model: FCDenseNet, options: TrainingOptions) -> None:
        super().__init__()
        self.model = model
        self.pose = PoseNet()
        self.photometric = PhotometricLoss(options.ssim_weight, options.auto_mask)
        self.smoothness = SmoothnessLoss(options.smoothness)
        self.smoothness_weight = options.smoothness_weight
        self.min_reprojection = options.min_reprojection

    def weights(self, epoch: int) -> tuple[float, float]:
        return 1.0, self.smoothness_weight

    def validation_weights(self) -> tuple[float, float]:
        return 1.0, self.smoothness_weight

    def forward(
        self, batch: dict[str, torch.Tensor], autocast: contextlib.AbstractContextManager
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(photometric_loss, smoothness_loss)``, each ``(B,)``."""
        if self.min_reprojection:
            return self._minimum_reprojection(batch, autocast)
        depth_j, depth_k = _depths(self.model, batch, autocast)
        T_k_from_j = self.pose(batch["image_j"], batch["image_k"])
        T_j_from_k = torch.linalg.inv(T_k_from_j)
        target_j, target_k = (batch["target_j"] + 1) / 2, (batch["target_k"] + 1) / 2
        mask, K = batch["fov_mask"], batch["K"]
        photometric = self.photometric(
            target_j, target_k, mask, depth_j, K, T_k_from_j
        ) + self.photometric(target_k, target_j, mask, depth_k, K, T_j_from_k)
        smoothness = self.smoothness(depth_j, target_j, mask) + self.smoothness(
            depth_k, target_k, mask
        )
        return photometric, smoothness

    def _minimum_reprojection(
        self, batch: dict[str, torch.Tensor], autocast: contextlib.AbstractContextManager
    ) -> tuple[torch.Tensor, torch.Tensor]:
        depth_j = _depth(self.model, batch["image_j"], autocast)
        poses = [self.pose(batch["image_j"], batch[f"image_{s}"]) for s in ("k", "l")]
        target_j = (batch["target_j"] + 1) / 2
        sources = [(batch[f"target_{s}"] + 1) / 2 for s in ("k", "l")]
        mask, K = batch["fov_mask"], batch["K"]
        photometric = self.photometric.minimum(target_j, sources, mask, depth_j, K, poses)
        return photometric, self.smoothness(depth_j, target_j, mask)


Objective = SiameseLoss | PhotometricObjective
OBJECTIVES = {"sparse_flow": SiameseLoss, "photometric": PhotometricObjective}


def make_objective(model: FCDenseNet, options: TrainingOptions) -> Objective:
    """The objective named by ``options.objective``."""
    return OBJECTIVES[options.objective](model, options)
