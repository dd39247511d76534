"""A batch's forward and backward in parts, each on its own thread (CPU training; issue 11).

On a CPU the FC-DenseNet's batch normalisation, ReLU and concatenations are memory-bound work on
small tensors, and a second thread inside each operation gains little: a forward and backward of
16 images of 96 x 128 took 1.55 s on one thread and 1.35 s on two, while the same 16 images as
two parts of 8, each on its own thread with one intra-op thread, took 0.95 s
(docs/throughput.md, "Two parts of the batch on two threads").

Each part runs on a replica of the objective that shares its parameters (so the optimizer's) but
has its own batch-norm buffers, so that no two threads write the same running statistics. The
parts' gradients are added in a fixed order, each weighted by its share of the pairs: the result
does not depend on which thread finishes first, and it is the gradient of the batch's mean loss
with batch normalisation over each part (as PyTorch's DistributedDataParallel without
SyncBatchNorm). After each optimizer step :meth:`BatchParts.average_buffers` sets every
replica's running statistics to their mean, which for equal parts is the running mean the whole
batch would give. One part is the plain step, bit for bit, and the default (``batch_parts: 1``):
batch normalisation over half batches scored 2.6 % worse on the validation subject.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import torch
from torch import nn

__all__ = ["BatchParts", "intra_op_threads", "part_shape", "resolve_batch_parts", "split_batch"]


Batch = dict[str, torch.Tensor]
Losses = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


def resolve_batch_parts(
    option: int | None, device: torch.device, threads: int, batch_size: int
) -> int:
    """Parts per batch for option ``batch_parts``: as given, or for ``None`` one per thread on a
    CPU (at most one per pair) and one on any other device, where one kernel fills the device."""
    if option is not None:
        return min(option, batch_size)
    if device.type != "cpu":
        return 1
    return max(1, min(threads, batch_size))


def part_shape(batch_size: int, parts: int, height: int, width: int) -> tuple[int, int, int, int]:
    """The network input of one part, ``(2 P, 3, height, width)``: both frames of its ``P`` pairs
    (``batch_size / parts`` rounded up); what the precision probe times."""
    return (2 * math.ceil(batch_size / parts), 3, height, width)


@contextlib.contextmanager
def intra_op_threads(count: int) -> Iterator[None]:
    """PyTorch's intra-op thread count set to ``count`` inside the block, restored after."""
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _pairs(batch: Batch) -> int:
    """The pairs of ``batch``: the first dimension of its tensors."""
    return len(next(iter(batch.values())))


def split_batch(batch: Batch, parts: int) -> list[Batch]:
    """``batch`` split along its first (pair) dimension into up to ``parts`` non-empty parts of
    near-equal size, in order."""
    chunks = zip(*(t.tensor_split(parts) for t in batch.values()), strict=True)
    return [dict(zip(batch, values, strict=True)) for values in chunks if len(values[0])]


def _sum_in_order(gradients: list[torch.Tensor | None]) -> torch.Tensor | None:
    """The sum of the parts' gradients of one parameter, added first to last (None: unused)."""
    present = [g for g in gradients if g is not None]
    if not present:
        return None
    total = present[0]
    for gradient in present[1:]:
        total = total + gradient
    return total


class _PartResult(NamedTuple):
    """One part's share of the batch's pairs, its ``(loss, a, b)`` and its parameters'
    gradients (of ``share * loss``)."""

    share: float
    losses: Losses
    gradients: tuple[torch.Tensor | None, ...]


def _share_parameters(replica: nn.Module, original: nn.Module) -> nn.Module:
    """``replica`` (a deep copy of ``original``) with ``original``'s parameter objects in place
    of its own; its buffers stay its own."""
    for mine, theirs in zip(replica.modules(), original.modules(), strict=True):
        for name, parameter in theirs._parameters.items():
            mine._parameters[name] = parameter
    return replica


class BatchParts:
    """Runs a batch of an objective in ``parts`` parts on as many threads at once.

    ``count`` is the number of parts; ``parameters`` are the objective's (shared by every
    replica, in ``objective.parameters()`` order). The caller sets the intra-op thread count
    (``torch.set_num_threads``), normally one thread per part.
    """

    def __init__(self, objective: nn.Module, parts: int) -> None:
        if parts < 1:
            raise ValueError(f"training: batch_parts must be at least 1, got {parts}")
        self.count = parts
        self.parameters = list(objective.parameters())
        self.replicas = [objective] + [
            _share_parameters(copy.deepcopy(objective), objective) for _ in range(parts - 1)
        ]
        self.pool = (
            ThreadPoolExecutor(parts, thread_name_prefix="batch-part") if parts > 1 else None
        )

    def map(self, function: Callable[[nn.Module, Batch], object], batch: Batch) -> list:
        """``function(replica, part)`` for each part of ``batch``, the parts on their own threads;
        the results in the parts' order."""
        parts = split_batch(batch, self.count)
        if self.pool is None:
            return [function(self.replicas[0], parts[0])]
        return list(self.pool.map(function, self.replicas, parts))

    def backward(
        self,
        batch: Batch,
        losses: Callable[[nn.Module, Batch], Losses],
        scale: Callable[[torch.Tensor], torch.Tensor] = lambda loss: loss,
    ) -> Losses | None:
        """The batch's ``(loss, a, b)`` from ``losses(objective, part)`` (each part's means over
        its pairs), weighted by the parts' shares of the pairs; sets each parameter's ``grad`` to
        the gradient of ``scale(loss)``. Returns None, with no gradient set, when a part's loss
        is not finite."""
        pairs = _pairs(batch)

        def part_backward(replica: nn.Module, part: Batch):
            share = _pairs(part) / pairs
            loss, a, b = losses(replica, part)
            if not torch.isfinite(loss):
                return None
            gradients = torch.autograd.grad(scale(loss * share), self.parameters, allow_unused=True)
            return _PartResult(share, (loss.detach(), a.detach(), b.detach()), gradients)

        results = self.map(part_backward, batch)
        if any(result is None for result in results):
            return None
        for index, parameter in enumerate(self.parameters):
            parameter.grad = _sum_in_order([result.gradients[index] for result in results])
        return tuple(
            sum(result.share * result.losses[term] for result in results) for term in range(3)
        )

    def average_buffers(self) -> None:
        """Every replica's floating-point buffers (batch-norm running statistics) set to their
        mean over the replicas."""
        if self.count == 1:
            return
        for buffers in zip(*(replica.buffers() for replica in self.replicas), strict=True):
            if buffers[0].is_floating_point():
                mean = torch.stack(buffers).mean(0)
                for buffer in buffers:
                    buffer.copy_(mean)

    def train(self, mode: bool = True) -> None:
        for replica in self.replicas:
            replica.train(mode)
