"""Device and autocast choice of training and prediction (options ``device``, ``autocast``)."""

from __future__ import annotations

import contextlib

import pytest
import torch

from endodepth.learning.device import autocast_context, resolve_autocast, resolve_device


def test_named_device_and_auto() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected


def test_autocast_names() -> None:
    cpu = torch.device("cpu")
    assert resolve_autocast("off", cpu) is None
    assert resolve_autocast("bf16", cpu) is torch.bfloat16
    assert resolve_autocast("fp16", cpu) is torch.float16
    assert resolve_autocast("auto", cpu) in (None, torch.bfloat16)
    with pytest.raises(ValueError, match="autocast must be"):
        resolve_autocast("fp8", cpu)


def test_autocast_context_runs_the_network_in_its_dtype() -> None:
    cpu = torch.device("cpu")
    assert isinstance(autocast_context(cpu, None), contextlib.nullcontext)
    layer = torch.nn.Linear(2, 2)
    with autocast_context(cpu, torch.bfloat16):
        assert layer(torch.zeros(1, 2)).dtype == torch.bfloat16
