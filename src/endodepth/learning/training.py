"""Siamese training of the depth network on one fold (paper, Fig. 1 and "Experiment Setup").

Read top to bottom as :func:`train` -> :meth:`Trainer.run_epoch` -> :func:`process_batch` ->
:func:`compute_losses`, then :meth:`Trainer.log_epoch` and :meth:`Trainer.save`: pairs of frames
-> the shared network predicts both depths -> the objective (the paper's: Depth Scaling -> Flow
from Depth and Depth Warping -> SFL + DCL, eq. 12; or a photometric baseline's,
:mod:`endodepth.learning.objectives`) -> SGD with momentum (or Adam), a triangular cyclic
learning rate and gradient clipping. A non-finite loss or gradient skips the step. After each epoch: validation loss on the
validation subjects, the running best (``checkpoints/best.pt``), the resumable checkpoint
(``checkpoints/last.pt``, with the curves so far). The declared outputs (``model.pt``, a copy
of ``best.pt``, and the curves) are written once, at the end: while training runs they do not
exist.

Every option is a field of :class:`TrainingOptions` (config section ``training:``).
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
import shutil
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from endodepth.atomic import atomic_path
from endodepth.learning.batch_parts import (
    BatchParts,
    intra_op_threads,
    part_shape,
    resolve_batch_parts,
)
from endodepth.learning.device import autocast_context, resolve_autocast, resolve_device
from endodepth.learning.losses import overall_loss
from endodepth.learning.model import FCDenseNet, ModelOptions, model_state, parameter_count
from endodepth.learning.objectives import Objective, make_objective
from endodepth.learning.pairs import EpochSampler, PairDataset, make_loader
from endodepth.learning.training_options import TrainingOptions
from endodepth.training_data.sparse_video import SparseVideo, load_sparse_video

__all__ = [
    "Trainer",
    "TrainingOptions",
    "TrainingOutputs",
    "compute_losses",
    "make_optimizer",
    "plot_curves",
    "process_batch",
    "train",
    "use_batch_parts",
]

log = logging.getLogger(__name__)

# Options that may change between a run and its resumption (they do not alter past epochs).
RESUMABLE_CHANGES = {"epochs", "num_workers", "log_every_s"}


@dataclass(frozen=True)
class TrainingOutputs:
    """Where a fold's training writes: the declared outputs and the undeclared checkpoints.

    ``checkpoint`` (last epoch, to resume) and ``best_checkpoint`` (the running best, copied to
    ``model`` when training ends) are not declared outputs, so they survive a killed job.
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


def compute_losses(
    objective: Objective,
    batch: dict[str, torch.Tensor],
    weights: tuple[float, float],
    dtype: torch.dtype | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The batch's ``(loss, a, b)``, each a scalar: the objective's two terms averaged over the
    pairs and ``loss = w_1 a + w_2 b`` (for the paper's objective eq. 12: ``lambda_1 SFL +
    lambda_2 DCL``); the network runs in autocast ``dtype`` (None: float32)."""
    a, b = objective(batch, autocast_context(batch["K"].device, dtype))
    a, b = a.mean(), b.mean()
    return overall_loss(a, b, *weights), a, b


def process_batch(
    parts: BatchParts,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    options: TrainingOptions,
    weights: tuple[float, float],
    dtype: torch.dtype | None,
) -> tuple[float, float, float] | None:
    """One optimizer step on a batch (on the model's device); returns (loss, a, b).

    Forward and backward of the batch's parts on their threads (:class:`BatchParts`: one part is
    the plain step), through the GradScaler (a no-op unless fp16); gradients clipped to
    ``grad_clip_norm``, one SGD step, the parts' batch-norm statistics averaged. Returns None,
    without touching the weights or the optimizer's momentum, when the loss or the gradient norm
    is not finite.
    """
    optimizer.zero_grad(set_to_none=True)
    losses = parts.backward(
        batch, lambda objective, part: compute_losses(objective, part, weights, dtype), scaler.scale
    )
    parts.average_buffers()
    if losses is None:
        return None
    scaler.unscale_(optimizer)
    norm = torch.nn.utils.clip_grad_norm_(parts.parameters, options.grad_clip_norm)
    if not torch.isfinite(norm):
        optimizer.zero_grad(set_to_none=True)
        scaler.update()
        return None
    scaler.step(optimizer)
    scaler.update()
    loss, a, b = losses
    return loss.item(), a.item(), b.item()


def use_batch_parts(options: TrainingOptions, device: torch.device) -> tuple[int, int]:
    """The parts of each batch (:func:`resolve_batch_parts`) and the intra-op threads of each:
    the job's threads shared out among the parts (one each on the usual 2 threads). Logs the
    choice."""
    threads = torch.get_num_threads()
    parts = resolve_batch_parts(options.batch_parts, device, threads, options.batch_size)
    part_threads = max(1, threads // parts)
    log.info(
        "batch_parts %s: each batch of %d pairs in %d part(s) at once, %d intra-op thread(s) each "
        "(%d threads for the job)",
        "auto" if options.batch_parts is None else options.batch_parts,
        options.batch_size,
        parts,
        part_threads,
        threads,
    )
    return parts, part_threads


def make_optimizer(
    module: torch.nn.Module, options: TrainingOptions
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.CyclicLR]:
    """SGD with momentum (paper, "Experiment Setup") or Adam (``optimizer: adam``, as the
    photometric baselines were trained), with the triangular cyclic learning rate."""
    if options.optimizer == "adam":
        optimizer = torch.optim.Adam(module.parameters(), lr=options.lr_min)
    else:
        optimizer = torch.optim.SGD(
            module.parameters(), lr=options.lr_min, momentum=options.momentum
        )
    scheduler = torch.optim.lr_scheduler.CyclicLR(
        optimizer,
        base_lr=options.lr_min,
        max_lr=options.lr_max,
        step_size_up=options.lr_half_cycle_steps,
        mode="triangular",
        cycle_momentum=False,
    )
    return optimizer, scheduler


def step_scheduler(scheduler: torch.optim.lr_scheduler.LRScheduler) -> None:
    """Advance the learning rate by one batch, also after a skipped step (docs/training.md).

    When a run's first batch was skipped, PyTorch warns that ``lr_scheduler.step()`` came before
    ``optimizer.step()``; that check is for schedulers stepped in the wrong order and does not
    apply to a schedule that counts batches, so the warning is silenced here.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", re.escape("Detected call of `lr_scheduler.step()` before"), UserWarning
        )
        scheduler.step()


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {name: t.to(device, non_blocking=True) for name, t in batch.items()}


def _save_atomic(obj: dict, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _copy_atomic(source: Path, path: Path) -> None:
    with atomic_path(path) as tmp:
        shutil.copyfile(source, tmp)


def _load_videos(folders: Sequence[str | Path]) -> tuple[list[SparseVideo], list[str]]:
    """The videos of ``folders`` split into their SfM segments (pairs stay within one), and
    a name for each."""
    videos, names = [], []
    for folder in folders:
        segments = load_sparse_video(folder).segment_videos()
        videos += segments
        names += (
            [str(folder)]
            if len(segments) == 1
            else [f"{folder} segment {s}" for s in range(len(segments))]
        )
    return videos, names


def _compatible(
    saved: dict, options: TrainingOptions, model_config: ModelOptions, data: str
) -> bool:
    current = {k: v for k, v in options.to_dict().items() if k not in RESUMABLE_CHANGES}
    previous = {k: v for k, v in saved["options"].items() if k not in RESUMABLE_CHANGES}
    same_data = saved.get("data") == data
    return previous == current and saved["model"] == model_config.to_dict() and same_data


def data_fingerprint(
    training_folders: Sequence[str | Path], validation_folders: Sequence[str | Path]
) -> str:
    """SHA-256 over the files of the training, then the validation sparse-data folders, in
    order: a checkpoint resumes only on the data it was trained on (after a video was added or
    a stage before training reran, Snakemake reruns ``train``, which must then start over)."""
    digest = hashlib.sha256()
    for role, folders in (("training", training_folders), ("validation", validation_folders)):
        for folder in map(Path, folders):
            digest.update(role.encode())
            for path in sorted(p for p in folder.rglob("*") if p.is_file()):
                with path.open("rb") as file:
                    content = hashlib.file_digest(file, "sha256").digest()
                digest.update(path.relative_to(folder).as_posix().encode() + content)
    return digest.hexdigest()


def pair_datasets(
    options: TrainingOptions,
    training_folders: Sequence[str | Path],
    validation_folders: Sequence[str | Path],
) -> tuple[PairDataset, PairDataset]:
    """The training pairs (seed ``seed``, augmented) and the validation pairs (``seed + 1``)."""
    train_videos, train_names = _load_videos(training_folders)
    val_videos, val_names = _load_videos(validation_folders)
    train_set = PairDataset(
        train_videos,
        options.frame_interval,
        options.min_points,
        options.seed,
        options.augment,
        names=train_names,
        targets=options.objective == "photometric",
        third=options.objective == "photometric" and options.min_reprojection,
    )
    val_set = PairDataset(
        val_videos,
        options.frame_interval,
        options.min_points,
        options.seed + 1,
        augment=False,
        names=val_names,
        targets=options.objective == "photometric",
        third=options.objective == "photometric" and options.min_reprojection,
    )
    log.info(
        "%d training anchor frames in %d videos, %d validation anchor frames in %d videos",
        len(train_set.anchors),
        len(training_folders),
        len(val_set.anchors),
        len(validation_folders),
    )
    return train_set, val_set


def initial_model(
    model_config: ModelOptions, options: TrainingOptions, device: torch.device
) -> FCDenseNet:
    """The network initialised from ``torch.manual_seed(seed)``, on ``device``."""
    torch.manual_seed(options.seed)
    model = FCDenseNet(model_config)
    log.info("FC-DenseNet %s: %d parameters", model_config.to_dict(), parameter_count(model))
    model = model.to(device)
    if options.channels_last:
        model = model.to(memory_format=torch.channels_last)
    return model


def validate(
    parts: BatchParts,
    loader: torch.utils.data.DataLoader,
    device: torch.device,
    dtype: torch.dtype | None,
) -> dict[str, float]:
    """Mean validation losses (eval-mode BN, no augmentation): ``val_loss`` and ``val_<term>``.

    ``val_loss`` weighs the terms with ``objective.validation_weights()`` in every epoch (for
    eq. 12 the DCL with ``lambda_2_after``) so that epochs before and after the lambda_2
    switch compare; the epoch's own weights are used for training only. Each batch runs in the
    training's parts (in eval mode a part's losses do not depend on the others).
    """

    def part_losses(objective: Objective, part: dict[str, torch.Tensor]):
        with torch.no_grad():
            return objective(part, autocast_context(device, dtype))

    parts.train(False)
    totals = np.zeros(2)
    count = 0
    for batch in loader:
        results = parts.map(part_losses, _to(batch, device))
        a, b = (torch.cat([result[term] for result in results]) for term in (0, 1))
        finite = torch.isfinite(a) & torch.isfinite(b)
        totals += [a[finite].sum().item(), b[finite].sum().item()]
        count += int(finite.sum())
    parts.train(True)
    a, b = totals / count if count else (math.nan, math.nan)
    objective = parts.replicas[0]
    w_1, w_2 = objective.validation_weights()
    first, second = objective.terms
    return {
        "val_loss": float(overall_loss(a, b, w_1, w_2)),
        f"val_{first}": float(a),
        f"val_{second}": float(b),
    }


TITLES = {
    "loss": "overall loss",
    "sfl": "SFL (eq. 10)",
    "dcl": "DCL (eq. 11)",
    "photometric": "photometric loss",
    "smoothness": "smoothness loss",
}


def plot_curves(history: pd.DataFrame, path: Path) -> None:
    """Training and validation loss per epoch, with the objective's two terms (SFL and DCL for
    the paper's), as a PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(12, 3.5), constrained_layout=True)
    names = [c.removeprefix("val_") for c in history.columns if c.startswith("val_")]
    for axis, name in zip(axes, names, strict=True):
        axis.plot(history["epoch"], history[f"train_{name}"], "o-", label="training")
        axis.plot(history["epoch"], history[f"val_{name}"], "s-", label="validation")
        axis.set_xlabel("epoch")
        axis.set_title(TITLES.get(name, name))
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


@dataclass
class EpochLosses:
    """Pair-weighted sums of (loss, SFL, DCL) over an epoch's finished steps, and skipped steps."""

    sums: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pairs: int = 0
    skipped: int = 0

    def add(self, losses: tuple[float, float, float], pairs: int) -> None:
        self.sums += np.array(losses) * pairs
        self.pairs += pairs

    def mean(self, index: int) -> float:
        """Mean over the pairs of loss (0), SFL (1) or DCL (2); 0 before any finished step."""
        return self.sums[index] / max(self.pairs, 1)


@dataclass
class Progress:
    """Wall-clock time of the run and of the current epoch: rates, data wait, when to log."""

    log_every_s: float
    run_start: float = field(default_factory=time.perf_counter)
    run_steps: int = 0
    epoch_start: float = 0.0
    last_log: float = 0.0
    fetch_start: float = 0.0
    wait: float = 0.0

    def start_epoch(self) -> None:
        self.epoch_start = self.last_log = self.fetch_start = time.perf_counter()
        self.wait = 0.0

    def batch_fetched(self) -> None:
        """The loader handed over a batch: the time since ``next_batch`` was data wait."""
        self.wait += time.perf_counter() - self.fetch_start

    def next_batch(self) -> None:
        self.fetch_start = time.perf_counter()

    def step_done(self) -> bool:
        """Counts a step; True (at most every ``log_every_s`` seconds) when a line is due."""
        self.run_steps += 1
        now = time.perf_counter()
        if now - self.last_log < self.log_every_s:
            return False
        self.last_log = now
        return True

    def epoch_seconds(self) -> float:
        return time.perf_counter() - self.epoch_start

    def seconds_per_step(self) -> float:
        return (time.perf_counter() - self.run_start) / self.run_steps


class Trainer:
    """The training of one fold, read top to bottom.

    :meth:`train` runs the epochs; :meth:`run_epoch` trains on an epoch's pairs, one
    :func:`process_batch` (which calls :func:`compute_losses`) per batch, and validates; after
    each epoch :meth:`log_epoch` and :meth:`save`. The constructor builds data, network,
    optimizer and scheduler, and resumes from ``outputs.checkpoint`` when it holds a compatible
    run (:meth:`resume`).
    """

    def __init__(
        self,
        options: TrainingOptions,
        model_config: ModelOptions,
        training_folders: Sequence[str | Path],
        validation_folders: Sequence[str | Path],
        outputs: TrainingOutputs,
    ) -> None:
        self.options, self.model_config, self.outputs = options, model_config, outputs
        self.data = data_fingerprint(training_folders, validation_folders)
        self.device = resolve_device(options.device)
        train_set, val_set = pair_datasets(options, training_folders, validation_folders)
        self.model = initial_model(model_config, options, self.device)
        part_count, self.part_threads = use_batch_parts(options, self.device)
        video = train_set.videos[0]
        shape = part_shape(options.batch_size, part_count, video.height, video.width)
        with intra_op_threads(self.part_threads):
            self.dtype = resolve_autocast(options.autocast, self.device, self.model, shape)
        log.info("device %s, autocast %s", self.device, self.dtype)
        self.objective = make_objective(self.model, options).to(self.device).train()
        self.optimizer, self.scheduler = make_optimizer(self.objective, options)
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=self.dtype == torch.float16)
        self.start_epoch, self.history, self.best_val_loss = 0, [], math.inf
        self.resume()
        self.parts = BatchParts(self.objective, part_count)
        self.sampler = EpochSampler(options.pairs_per_epoch)
        pin = self.device.type == "cuda"
        self.loader = make_loader(
            train_set, self.sampler, options.batch_size, options.num_workers, pin
        )
        self.val_loader = make_loader(
            val_set, EpochSampler(options.validation_pairs), options.batch_size, 0, pin
        )
        self.steps_per_epoch = math.ceil(options.pairs_per_epoch / options.batch_size)
        self.progress = Progress(options.log_every_s)

    def resume(self) -> None:
        """Restore the state of ``outputs.checkpoint`` if it was written with these options,
        network and training data (:func:`data_fingerprint`)."""
        path = self.outputs.checkpoint
        if not path.is_file():
            return
        saved = torch.load(path, map_location=self.device, weights_only=True)
        if not _compatible(saved, self.options, self.model_config, self.data):
            log.info("ignoring %s: it was written with other options or training data", path)
            return
        self.objective.load_state_dict(saved["objective"])
        self.optimizer.load_state_dict(saved["optimizer"])
        self.scheduler.load_state_dict(saved["scheduler"])
        self.scaler.load_state_dict(saved["scaler"])
        self.start_epoch = int(saved["epoch"]) + 1
        self.best_val_loss = float(saved["best_val_loss"])
        self.history = pd.DataFrame(saved["history"]).to_dict("records")
        log.info("resuming from %s after epoch %d", path, self.start_epoch - 1)

    def train(self) -> pd.DataFrame:
        """Epochs ``start_epoch .. epochs - 1``; returns the training curves (one row per epoch)."""
        with intra_op_threads(self.part_threads):
            for epoch in range(self.start_epoch, self.options.epochs):
                record = self.run_epoch(epoch)
                self.history.append(record)
                self.log_epoch(record)
                self.save(epoch, record["val_loss"])
        return self.finish()

    def run_epoch(self, epoch: int) -> dict[str, float]:
        """Train on epoch ``epoch``'s pairs, then validate; returns its row of the curves."""
        self.sampler.set_epoch(epoch)
        weights = self.objective.weights(epoch)
        first, second = self.objective.terms
        losses = EpochLosses()
        self.progress.start_epoch()
        for step, batch in enumerate(self.loader):
            self.progress.batch_fetched()
            batch = _to(batch, self.device)
            step_losses = process_batch(
                self.parts,
                batch,
                self.optimizer,
                self.scaler,
                self.options,
                weights,
                self.dtype,
            )
            if step_losses is None:
                losses.skipped += 1
                log.warning(
                    "epoch %d step %d: non-finite loss or gradient, step skipped", epoch, step
                )
            else:
                losses.add(step_losses, len(batch["K"]))
            step_scheduler(self.scheduler)
            if self.progress.step_done():
                self.log_progress(epoch, step, losses)
            self.progress.next_batch()
        train_seconds = self.progress.epoch_seconds()
        record = {
            "epoch": epoch,
            "lambda_2": weights[1],
            "lr": self.scheduler.get_last_lr()[0],
            "train_loss": losses.mean(0),
            f"train_{first}": losses.mean(1),
            f"train_{second}": losses.mean(2),
            "skipped_steps": losses.skipped,
            "pairs_per_s": self.options.pairs_per_epoch / train_seconds,
            "data_wait_share": self.progress.wait / train_seconds,
        }
        record |= validate(self.parts, self.val_loader, self.device, self.dtype)
        record["seconds"] = self.progress.epoch_seconds()
        return record

    def log_progress(self, epoch: int, step: int, losses: EpochLosses) -> None:
        """The progress line within an epoch: mean loss so far, pairs/s, data wait, ETA."""
        seconds = self.progress.epoch_seconds()
        remaining = (self.options.epochs - epoch) * self.steps_per_epoch - step - 1
        log.info(
            "epoch %d step %d/%d mean loss %.4f: %.2f pairs/s, data wait %.1f %%, ETA %.0f s",
            epoch,
            step + 1,
            self.steps_per_epoch,
            losses.mean(0),
            (step + 1) * self.options.batch_size / seconds,
            100 * self.progress.wait / seconds,
            remaining * self.progress.seconds_per_step(),
        )

    def log_epoch(self, record: dict[str, float]) -> None:
        """The line of a finished epoch: training and validation losses, pairs/s, data wait."""
        first, second = self.objective.terms
        log.info(
            "epoch %d: train %.4f, val %.4f (%s %.4f, %s %.4f), %.2f pairs/s, data wait %.1f %%",
            record["epoch"],
            record["train_loss"],
            record["val_loss"],
            first,
            record[f"val_{first}"],
            second,
            record[f"val_{second}"],
            record["pairs_per_s"],
            100 * record["data_wait_share"],
        )

    def save(self, epoch: int, val_loss: float) -> None:
        """After an epoch: ``best.pt`` when ``val_loss`` is the best so far, then ``last.pt``
        (everything :meth:`resume` restores, the curves so far included)."""
        state = model_state(self.model)
        if val_loss < self.best_val_loss:
            self.best_val_loss = val_loss
            best = state | {"epoch": epoch, "val_loss": val_loss}
            _save_atomic(best, self.outputs.best_checkpoint)
            log.info(
                "epoch %d: best validation loss so far, wrote %s",
                epoch,
                self.outputs.best_checkpoint,
            )
        last = state | {
            "epoch": epoch,
            "best_val_loss": self.best_val_loss,
            "objective": self.objective.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "options": self.options.to_dict(),
            "data": self.data,
            "history": pd.DataFrame(self.history).to_dict("list"),
        }
        _save_atomic(last, self.outputs.checkpoint)

    def finish(self) -> pd.DataFrame:
        """Write ``model.pt`` (a copy of ``best.pt``) and the final curves; return the curves."""
        outputs = self.outputs
        frame = pd.DataFrame(self.history)
        if frame.empty or not outputs.best_checkpoint.is_file():
            raise RuntimeError(
                f"training wrote no model to {outputs.model}: epochs is {self.options.epochs} "
                "and the validation loss was never finite; check the validation videos' sparse data"
            )
        _write_curves(frame, outputs)
        _copy_atomic(outputs.best_checkpoint, outputs.model)
        log.info("wrote %s (copy of %s)", outputs.model, outputs.best_checkpoint)
        return frame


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
    return Trainer(options, model_config, training_folders, validation_folders, outputs).train()
