"""The options of the Siamese training (config section ``training``), apart from the training
code so that the workflow can check them when it starts without importing torch.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from typing import ClassVar

from endodepth.options import StageOptions

__all__ = ["DEVICE_NAMES", "OBJECTIVE_NAMES", "TrainingOptions", "check_device_name"]

DEVICE_NAMES = re.compile(r"auto|cpu|cuda(:[0-9]+)?|mps")
"""The values the option ``device`` accepts (torch device strings this project runs on)."""


OBJECTIVE_NAMES = ("sparse_flow", "photometric")
"""``sparse_flow``: the paper's SFL + DCL (eq. 12); ``photometric``: the baselines' warping loss
with a pose network (:mod:`endodepth.learning.objectives`)."""


def check_device_name(name: str) -> None:
    """Raise ``ValueError`` unless ``name`` is ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``."""
    if not DEVICE_NAMES.fullmatch(name):
        raise ValueError(
            f"config training.device is {name!r}: use auto, cpu, cuda, cuda:N (a GPU index) or mps"
        )


@dataclass(frozen=True)
class TrainingOptions(StageOptions):
    """All training options (config section ``training``), with the paper's values where it
    gives them."""

    section: ClassVar[str] = "training"

    seed: int = 0
    objective: str = "sparse_flow"
    device: str = "auto"
    epochs: int = 80
    pairs_per_epoch: int = 2000
    validation_pairs: int = 200
    batch_size: int = 8
    frame_interval: tuple[int, int] = (5, 30)
    min_points: int = 10
    augment: bool = True
    lambda_1: float = 20.0
    lambda_2_before: float = 0.1
    lambda_2_after: float = 5.0
    lambda_2_switch_epoch: int = 20
    consistency: str = "paper"
    depth_scaling_epsilon: float = 1e-8
    depth_scaling_min_relative_depth: float | None = None
    warp_mask_threshold: float = 0.9
    ssim_weight: float = 0.85
    auto_mask: bool = False
    min_reprojection: bool = False
    smoothness: str = "edge_aware"
    smoothness_weight: float = 1e-3
    optimizer: str = "sgd"
    lr_min: float = 1e-4
    lr_max: float = 1e-3
    lr_half_cycle_steps: int = 2000
    momentum: float = 0.9
    grad_clip_norm: float = 10.0
    channels_last: bool = True
    autocast: str = "auto"
    batch_parts: int | None = 1
    num_workers: int = 1
    log_every_s: float = 30.0

    def __post_init__(self) -> None:
        """Checks the JSON schema cannot express (config validated at the edge: the workflow
        builds these options when it starts)."""
        low, high = self.frame_interval
        if low > high:
            raise ValueError(
                f"config training.frame_interval is [{low}, {high}]: it is [min, max] of |j - k|, "
                "so min must not exceed max (paper: [5, 30])"
            )
        if self.lr_min > self.lr_max:
            raise ValueError(
                f"config training: lr_min ({self.lr_min}) exceeds lr_max ({self.lr_max}); the "
                "cyclic learning rate runs from lr_min up to lr_max (paper: 1e-4 to 1e-3)"
            )
        check_device_name(self.device)
        if self.objective not in OBJECTIVE_NAMES:
            raise ValueError(
                f"config training.objective is {self.objective!r}: use one of {OBJECTIVE_NAMES}"
            )

    def to_dict(self) -> dict:
        values = asdict(self)
        values["frame_interval"] = list(self.frame_interval)
        return values
