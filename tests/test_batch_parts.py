"""BatchParts: a batch's forward and backward in parts on threads gives the batch's gradient."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from endodepth.learning.batch_parts import BatchParts, resolve_batch_parts, split_batch


class Objective(nn.Module):
    """A small convolutional objective with (``norm=True``) or without batch normalisation;
    returns the per-pair terms ``(a, b)`` as the project's objectives do."""

    def __init__(self, norm: bool) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.net = nn.Sequential(
            nn.Conv2d(3, 8, 3, padding=1),
            nn.BatchNorm2d(8) if norm else nn.Identity(),
            nn.ReLU(),
            nn.Conv2d(8, 1, 3, padding=1),
        )

    def forward(self, batch):
        out = self.net(batch["image"])
        a = (out - batch["target"]).abs().mean(dim=(1, 2, 3))
        b = out.square().mean(dim=(1, 2, 3))
        return a, b


def losses(objective, part):
    a, b = objective(part)
    a, b = a.mean(), b.mean()
    return a + 0.5 * b, a, b


def make_batch(pairs: int = 6) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return {
        "image": torch.randn(pairs, 3, 10, 12, generator=generator),
        "target": torch.randn(pairs, 1, 10, 12, generator=generator),
        "K": torch.eye(3).expand(pairs, 3, 3),
    }


def gradients(parameters) -> list[torch.Tensor]:
    return [p.grad.clone() for p in parameters]


def test_split_batch_keeps_the_pairs_in_order_and_drops_empty_parts() -> None:
    batch = make_batch(5)
    parts = split_batch(batch, 2)
    assert [len(p["K"]) for p in parts] == [3, 2]
    for name in batch:
        assert torch.equal(torch.cat([p[name] for p in parts]), batch[name])
    assert [len(p["K"]) for p in split_batch(make_batch(2), 4)] == [1, 1]


def test_one_part_is_the_plain_backward_bit_for_bit() -> None:
    objective, batch = Objective(norm=True), make_batch()
    reference = copy.deepcopy(objective)
    loss, _, _ = losses(reference, batch)
    loss.backward()
    parts = BatchParts(objective, 1)
    got, _, _ = parts.backward(batch, losses)
    assert torch.equal(got, loss.detach())
    for mine, theirs in zip(parts.parameters, reference.parameters(), strict=True):
        assert torch.equal(mine.grad, theirs.grad)


def test_without_batch_norm_unequal_parts_give_the_whole_batch_gradient() -> None:
    """The loss is a mean over pairs: parts weighted by their share of the pairs (here 3, 2, 2)
    give the whole batch's loss and gradient."""
    objective, batch = Objective(norm=False), make_batch(7)
    reference = copy.deepcopy(objective)
    loss, a, b = losses(reference, batch)
    loss.backward()
    parts = BatchParts(objective, 3)
    got = parts.backward(batch, losses)
    for value, expected in zip(got, (loss, a, b), strict=True):
        assert value.item() == pytest.approx(expected.item(), rel=1e-6)
    for mine, theirs in zip(parts.parameters, reference.parameters(), strict=True):
        torch.testing.assert_close(mine.grad, theirs.grad, rtol=1e-5, atol=1e-7)


def test_with_batch_norm_each_part_is_normalised_over_its_own_pairs() -> None:
    """The gradient is the share-weighted sum of each part's own gradient (batch norm over the
    part), computed here one part after the other on separate copies; and the averaged running
    mean is the one the whole batch gives."""
    objective, batch = Objective(norm=True), make_batch(6)
    expected = None
    running = []
    for part in split_batch(batch, 2):
        copy_ = copy.deepcopy(objective)
        loss, _, _ = losses(copy_, part)
        grads = torch.autograd.grad(loss * 0.5, list(copy_.parameters()))
        expected = (
            grads if expected is None else [e + g for e, g in zip(expected, grads, strict=True)]
        )
        running.append(copy_.net[1].running_mean)
    whole = copy.deepcopy(objective)
    losses(whole, batch)
    parts = BatchParts(objective, 2)
    parts.backward(batch, losses)
    for mine, theirs in zip(parts.parameters, expected, strict=True):
        torch.testing.assert_close(mine.grad, theirs, rtol=1e-5, atol=1e-7)
    parts.average_buffers()
    for replica in parts.replicas:
        torch.testing.assert_close(replica.net[1].running_mean, (running[0] + running[1]) / 2)
        torch.testing.assert_close(replica.net[1].running_mean, whole.net[1].running_mean)
    assert objective.net[1].num_batches_tracked.item() == 1


def test_parts_on_threads_are_deterministic_and_share_the_parameters() -> None:
    results = []
    for _ in range(2):
        objective = Objective(norm=True)
        parts = BatchParts(objective, 2)
        for _ in range(3):
            parts.backward(make_batch(8), losses)
            with torch.no_grad():
                for p in parts.parameters:
                    p -= 0.1 * p.grad
            parts.average_buffers()
        assert parts.replicas[1].net[0].weight is objective.net[0].weight
        assert parts.replicas[1].net[1].running_var is not objective.net[1].running_var
        results.append(gradients(parts.parameters) + [objective.net[1].running_var.clone()])
    for first, second in zip(*results, strict=True):
        assert torch.equal(first, second)


def test_a_non_finite_part_sets_no_gradient() -> None:
    objective, batch = Objective(norm=False), make_batch(4)
    batch["target"][3] = float("nan")
    parts = BatchParts(objective, 2)
    assert parts.backward(batch, losses) is None
    assert all(p.grad is None for p in parts.parameters)


def test_auto_is_one_part_per_thread_on_a_cpu_and_one_on_a_gpu() -> None:
    cpu, gpu = torch.device("cpu"), torch.device("cuda")
    assert resolve_batch_parts(None, cpu, threads=2, batch_size=8) == 2
    assert resolve_batch_parts(None, cpu, threads=16, batch_size=8) == 8
    assert resolve_batch_parts(None, gpu, threads=16, batch_size=8) == 1
    assert resolve_batch_parts(3, gpu, threads=1, batch_size=8) == 3
