"""Siamese training of the depth network on one fold (paper, Fig. 1 and "Experiment Setup").

One loop, top to bottom: pairs of frames -> the shared network predicts both depths -> Depth
Scaling -> Flow from Depth and Depth Warping -> SFL + DCL (eq. 12) -> SGD with momentum, a
triangular cyclic learning rate and gradient clipping. A non-finite loss or gradient skips the
step. After each epoch: validation loss on the validation subjects, the best checkpoint
(``model.pt``, copied from ``checkpoints/best.pt``), the resumable checkpoint
(``checkpoints/last.pt``) and the training curves.

Every option is a field of :class:`TrainingOptions` (config section ``training:``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd
import torch

from endodepth.atomic import atomic_path
from endodepth.learning.layers import DepthScaling, DepthWarping, FlowFromDepth, backproject_depth
from endodepth.learning.losses import (
    DepthConsistencyLoss,
    LambdaSchedule,
    SparseFlowLoss,
    overall_loss,
)
from endodepth.learning.model import FCDenseNet, ModelOptions, parameter_count
from endodepth.learning.pairs import EpochSampler, PairDataset, make_loader
from endodepth.options import StageOptions
from endodepth.training_data.sparse_video import SparseVideo, load_sparse_video

__all__ = [
    "SiameseLoss",
    "TrainingOptions",
    "TrainingOutputs",
    "make_optimizer",
    "plot_curves",
    "resolve_autocast",
    "resolve_device",
    "train",
    "training_step",
]

log = logging.getLogger(__name__)

# Options that may change between a run and its resumption (they do not alter past epochs).
RESUMABLE_CHANGES = {"epochs", "num_workers", "log_every_s"}


@dataclass(frozen=True)
class TrainingOptions(StageOptions):
    """All training options (config section ``training``), with the paper's values where it
    gives them."""

    section: ClassVar[str] = "training"

    seed: int = 0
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
    lr_min: float = 1e-4
    lr_max: float = 1e-3
    lr_half_cycle_steps: int = 2000
    momentum: float = 0.9
    grad_clip_norm: float = 10.0
    channels_last: bool = True
    autocast: str = "auto"
    num_workers: int = 1
    log_every_s: float = 30.0

    def to_dict(self) -> dict:
        values = asdict(self)
        values["frame_interval"] = list(self.frame_interval)
        return values

    @property
    def schedule(self) -> LambdaSchedule:
        return LambdaSchedule(
            self.lambda_1, self.lambda_2_before, self.lambda_2_after, self.lambda_2_switch_epoch
        )


@dataclass(frozen=True)
class TrainingOutputs:
    """Where a fold's training writes: the declared outputs and the undeclared checkpoints.

    ``checkpoint`` (last epoch, to resume) and ``best_checkpoint`` (a copy of ``model.pt`` that
    restores it when Snakemake deleted the outputs of a killed job) are not declared outputs.
    """

    model: Path
    curves_csv: Path
    curves_png: Path
    checkpoint: Path
    best_checkpoint: Path

    @classmethod
    def in_folder(cls, folder: str | Path) -> TrainingOutputs:
        folder = Path(folder)
        return cls(
            folder / "model.pt",
            folder / "training_curves.csv",
            folder / "training_curves.png",
            folder / "checkpoints" / "last.pt",
            folder / "checkpoints" / "best.pt",
        )


class SiameseLoss(torch.nn.Module):
    """The two-branch network with its layers and losses: a batch of pairs -> losses ``(B,)``.

    Both frames go through the one network (shared weights) in one batch of ``2B``; the layers
    and losses run in float32 whatever the network's autocast precision.
    """

    def __init__(self, model: FCDenseNet, options: TrainingOptions) -> None:
        super().__init__()
        self.model = model
        self.scaling = DepthScaling(
            options.depth_scaling_epsilon, options.depth_scaling_min_relative_depth
        )
        self.flow = FlowFromDepth()
        self.warping = DepthWarping(options.warp_mask_threshold)
        self.flow_loss = SparseFlowLoss(options.depth_scaling_epsilon)
        self.consistency_loss = DepthConsistencyLoss(
            options.consistency, options.depth_scaling_epsilon
        )

    def forward(
        self, batch: dict[str, torch.Tensor], autocast: contextlib.AbstractContextManager
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(flow_loss, consistency_loss)``, each ``(B,)``."""
        images = torch.cat([batch["image_j"], batch["image_k"]])
        if self.model.first_conv.weight.is_contiguous(memory_format=torch.channels_last):
            images = images.contiguous(memory_format=torch.channels_last)
        with autocast:
            depth = self.model(images)
        depth_j, depth_k = depth.float().contiguous().chunk(2)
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


def training_step(
    siamese: SiameseLoss,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    options: TrainingOptions,
    lambda_2: float,
) -> tuple[float, float, float] | None:
    """One optimizer step on a batch (on the model's device); returns (loss, SFL, DCL).

    Returns None, without touching the weights or the optimizer's momentum, when the loss or
    the gradient norm is not finite.
    """
    device = batch["K"].device
    dtype = resolve_autocast(options.autocast, device)
    sfl, dcl = siamese(batch, _autocast(device, dtype))
    sfl, dcl = sfl.mean(), dcl.mean()
    loss = overall_loss(sfl, dcl, options.lambda_1, lambda_2)
    optimizer.zero_grad(set_to_none=True)
    if not torch.isfinite(loss):
        return None
    scaler.scale(loss).backward()
    scaler.unscale_(optimizer)
    norm = torch.nn.utils.clip_grad_norm_(siamese.model.parameters(), options.grad_clip_norm)
    if not torch.isfinite(norm):
        optimizer.zero_grad(set_to_none=True)
        scaler.update()
        return None
    scaler.step(optimizer)
    scaler.update()
    return loss.item(), sfl.item(), dcl.item()


def make_optimizer(
    model: FCDenseNet, options: TrainingOptions
) -> tuple[torch.optim.SGD, torch.optim.lr_scheduler.CyclicLR]:
    """SGD with momentum and the triangular cyclic learning rate (paper, "Experiment Setup")."""
    optimizer = torch.optim.SGD(model.parameters(), lr=options.lr_min, momentum=options.momentum)
    scheduler = torch.optim.lr_scheduler.CyclicLR(
        optimizer,
        base_lr=options.lr_min,
        max_lr=options.lr_max,
        step_size_up=options.lr_half_cycle_steps,
        mode="triangular",
        cycle_momentum=False,
    )
    return optimizer, scheduler


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; otherwise the named device."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def cpu_supports_bf16() -> bool:
    """Whether oneDNN has native bf16 kernels on this CPU (AVX512-BF16 or AMX)."""
    return bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )


def resolve_autocast(name: str, device: torch.device) -> torch.dtype | None:
    """Autocast dtype of the network for option ``autocast``.

    ``off`` -> None; ``auto`` -> bf16 on a bf16 GPU or a CPU with native bf16, fp16 on an
    older GPU, None on a CPU without bf16; ``bf16`` and ``fp16`` as named.
    """
    if name == "off":
        return None
    if name == "bf16":
        return torch.bfloat16
    if name == "fp16":
        return torch.float16
    if name != "auto":
        raise ValueError(f"training: autocast must be auto, off, bf16 or fp16, got {name!r}")
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return torch.bfloat16 if cpu_supports_bf16() else None


def _autocast(device: torch.device, dtype: torch.dtype | None) -> contextlib.AbstractContextManager:
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {name: t.to(device, non_blocking=True) for name, t in batch.items()}


def _save_atomic(obj: dict, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _copy_atomic(source: Path, path: Path) -> None:
    with atomic_path(path) as tmp:
        shutil.copyfile(source, tmp)


def _load_videos(folders: Sequence[str | Path]) -> list[SparseVideo]:
    return [load_sparse_video(folder) for folder in folders]


def _compatible(saved: dict, options: TrainingOptions, model_config: ModelOptions) -> bool:
    current = {k: v for k, v in options.to_dict().items() if k not in RESUMABLE_CHANGES}
    previous = {k: v for k, v in saved["options"].items() if k not in RESUMABLE_CHANGES}
    return previous == current and saved["model"] == model_config.to_dict()


def validate(
    siamese: SiameseLoss,
    loader: torch.utils.data.DataLoader,
    device: torch.device,
    dtype: torch.dtype | None,
    schedule: LambdaSchedule,
) -> dict[str, float]:
    """Mean validation losses (eval-mode BN, no augmentation).

    ``val_loss`` weighs the DCL with ``lambda_2_after`` in every epoch so that epochs before and
    after the lambda_2 switch compare; the epoch's own weight is used for training only.
    """
    siamese.eval()
    totals = np.zeros(2)
    count = 0
    with torch.no_grad():
        for batch in loader:
            sfl, dcl = siamese(_to(batch, device), _autocast(device, dtype))
            finite = torch.isfinite(sfl) & torch.isfinite(dcl)
            totals += [sfl[finite].sum().item(), dcl[finite].sum().item()]
            count += int(finite.sum())
    siamese.train()
    sfl, dcl = totals / max(count, 1) if count else (math.nan, math.nan)
    loss = overall_loss(sfl, dcl, schedule.lambda_1, schedule.lambda_2_after)
    return {"val_loss": float(loss), "val_sfl": float(sfl), "val_dcl": float(dcl)}


def plot_curves(history: pd.DataFrame, path: Path) -> None:
    """Training and validation loss per epoch, with SFL and DCL, as a PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(12, 3.5), constrained_layout=True)
    panels = [("loss", "overall loss (eq. 12)"), ("sfl", "SFL (eq. 10)"), ("dcl", "DCL (eq. 11)")]
    for axis, (name, title) in zip(axes, panels, strict=True):
        axis.plot(history["epoch"], history[f"train_{name}"], "o-", label="training")
        axis.plot(history["epoch"], history[f"val_{name}"], "s-", label="validation")
        axis.set_xlabel("epoch")
        axis.set_title(title)
        axis.set_yscale("log")
        axis.grid(alpha=0.3)
    axes[0].legend()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=100)
    plt.close(figure)


def _write_curves(history: pd.DataFrame, outputs: TrainingOutputs) -> None:
    with atomic_path(outputs.curves_csv) as tmp:
        history.to_csv(tmp, index=False)
    plot_curves(history, outputs.curves_png)


def train(
    options: TrainingOptions,
    model_config: ModelOptions,
    training_folders: Sequence[str | Path],
    validation_folders: Sequence[str | Path],
    outputs: TrainingOutputs,
) -> pd.DataFrame:
    """Train one fold; resume from ``outputs.checkpoint`` when it holds a compatible run.

    Returns the training curves (one row per epoch), also written to ``outputs.curves_csv``.
    """
    device = resolve_device(options.device)
    dtype = resolve_autocast(options.autocast, device)
    log.info("device %s, autocast %s, %d threads", device, dtype, torch.get_num_threads())
    train_set = PairDataset(
        _load_videos(training_folders),
        options.frame_interval,
        options.min_points,
        options.seed,
        options.augment,
        names=[str(f) for f in training_folders],
    )
    val_set = PairDataset(
        _load_videos(validation_folders),
        options.frame_interval,
        options.min_points,
        options.seed + 1,
        augment=False,
        names=[str(f) for f in validation_folders],
    )
    log.info(
        "%d training anchor frames in %d videos, %d validation anchor frames in %d videos",
        len(train_set.anchors),
        len(training_folders),
        len(val_set.anchors),
        len(validation_folders),
    )

    torch.manual_seed(options.seed)
    model = FCDenseNet(model_config)
    log.info("FC-DenseNet %s: %d parameters", model_config.to_dict(), parameter_count(model))
    model = model.to(device)
    if options.channels_last:
        model = model.to(memory_format=torch.channels_last)
    siamese = SiameseLoss(model, options).train()
    optimizer, scheduler = make_optimizer(model, options)
    scaler = torch.amp.GradScaler(device.type, enabled=dtype == torch.float16)
    schedule = options.schedule

    start_epoch, history, best = 0, [], math.inf
    if outputs.checkpoint.is_file():
        saved = torch.load(outputs.checkpoint, map_location=device, weights_only=True)
        if _compatible(saved, options, model_config):
            model.load_state_dict(saved["state_dict"])
            optimizer.load_state_dict(saved["optimizer"])
            scheduler.load_state_dict(saved["scheduler"])
            scaler.load_state_dict(saved["scaler"])
            start_epoch, best = int(saved["epoch"]) + 1, float(saved["best_val_loss"])
            history = pd.DataFrame(saved["history"]).to_dict("records")
            log.info("resuming from %s after epoch %d", outputs.checkpoint, start_epoch - 1)
        else:
            log.info("ignoring %s: it was written with other options", outputs.checkpoint)

    sampler = EpochSampler(options.pairs_per_epoch)
    pin = device.type == "cuda"
    loader = make_loader(train_set, sampler, options.batch_size, options.num_workers, pin)
    val_loader = make_loader(
        val_set, EpochSampler(options.validation_pairs), options.batch_size, 0, pin
    )
    steps_per_epoch = math.ceil(options.pairs_per_epoch / options.batch_size)
    run_start, run_steps = time.perf_counter(), 0
    for epoch in range(start_epoch, options.epochs):
        sampler.set_epoch(epoch)
        lambda_2 = schedule.lambda_2(epoch)
        sums, pairs, skipped, wait = np.zeros(3), 0, 0, 0.0
        epoch_start = last_log = time.perf_counter()
        fetch_start = epoch_start
        for step, batch in enumerate(loader):
            wait += time.perf_counter() - fetch_start
            losses = training_step(
                siamese, _to(batch, device), optimizer, scaler, options, lambda_2
            )
            if losses is None:
                skipped += 1
                log.warning(
                    "epoch %d step %d: non-finite loss or gradient, step skipped", epoch, step
                )
            else:
                sums += np.array(losses) * len(batch["K"])
                pairs += len(batch["K"])
            scheduler.step()
            run_steps += 1
            now = time.perf_counter()
            if now - last_log >= options.log_every_s:
                last_log = now
                rate = (step + 1) * options.batch_size / (now - epoch_start)
                remaining = (options.epochs - epoch) * steps_per_epoch - step - 1
                eta = remaining * (now - run_start) / run_steps
                log.info(
                    "epoch %d step %d/%d mean loss %.4f: %.2f pairs/s, data wait %.1f %%, ETA %.0f s",
                    epoch,
                    step + 1,
                    steps_per_epoch,
                    sums[0] / max(pairs, 1),
                    rate,
                    100 * wait / (now - epoch_start),
                    eta,
                )
            fetch_start = time.perf_counter()
        train_seconds = time.perf_counter() - epoch_start
        record = {
            "epoch": epoch,
            "lambda_2": lambda_2,
            "lr": scheduler.get_last_lr()[0],
            "train_loss": sums[0] / max(pairs, 1),
            "train_sfl": sums[1] / max(pairs, 1),
            "train_dcl": sums[2] / max(pairs, 1),
            "skipped_steps": skipped,
            "pairs_per_s": options.pairs_per_epoch / train_seconds,
            "data_wait_share": wait / train_seconds,
        }
        record |= validate(siamese, val_loader, device, dtype, schedule)
        record["seconds"] = time.perf_counter() - epoch_start
        history.append(record)
        log.info(
            "epoch %d: train %.4f, val %.4f (SFL %.4f, DCL %.4f), %.2f pairs/s, data wait %.1f %%",
            epoch,
            record["train_loss"],
            record["val_loss"],
            record["val_sfl"],
            record["val_dcl"],
            record["pairs_per_s"],
            100 * record["data_wait_share"],
        )
        state = {"state_dict": model.state_dict(), "model": model_config.to_dict()}
        if record["val_loss"] < best:
            best = record["val_loss"]
            _save_atomic(state | {"epoch": epoch, "val_loss": best}, outputs.best_checkpoint)
            _copy_atomic(outputs.best_checkpoint, outputs.model)
            log.info("epoch %d: best validation loss so far, wrote %s", epoch, outputs.model)
        _save_atomic(
            state
            | {
                "epoch": epoch,
                "best_val_loss": best,
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "scaler": scaler.state_dict(),
                "options": options.to_dict(),
                "history": pd.DataFrame(history).to_dict("list"),
            },
            outputs.checkpoint,
        )
        _write_curves(pd.DataFrame(history), outputs)
    if not outputs.model.is_file() and outputs.best_checkpoint.is_file():
        _copy_atomic(outputs.best_checkpoint, outputs.model)
        log.info("restored %s from %s", outputs.model, outputs.best_checkpoint)
    frame = pd.DataFrame(history)
    if frame.empty or not outputs.model.is_file():
        raise RuntimeError(
            f"training wrote no model to {outputs.model}: epochs is {options.epochs} and the "
            "validation loss was never finite; check the validation videos' sparse data"
        )
    _write_curves(frame, outputs)
    return frame
