"""Device and autocast choice of training and prediction (options ``device``, ``autocast``)."""

from __future__ import annotations

import contextlib
import logging
import math

import pytest
import torch
from test_model import SMALL

from endodepth.learning import device as device_module
from endodepth.learning.device import (
    autocast_context,
    choose_cpu_autocast,
    precision_seconds,
    resolve_autocast,
    resolve_device,
)
from endodepth.learning.model import FCDenseNet


def test_named_device_and_auto() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected


def test_autocast_names() -> None:
    cpu = torch.device("cpu")
    assert resolve_autocast("off", cpu) is None
    assert resolve_autocast("bf16", cpu) is torch.bfloat16
    assert resolve_autocast("fp16", cpu) is torch.float16
    with pytest.raises(ValueError, match="autocast must be"):
        resolve_autocast("fp8", cpu)
    with pytest.raises(ValueError, match="needs the model and input shape"):
        resolve_autocast("auto", cpu)


def test_auto_on_a_cpu_takes_the_faster_precision_and_logs_why(monkeypatch, caplog) -> None:
    """bf16 only when oneDNN has it and it is at least BF16_MIN_SPEEDUP times faster."""
    model, shape = FCDenseNet(SMALL), (2, 3, 16, 16)
    cases = [(True, {None: 1.0, torch.bfloat16: 0.5}, torch.bfloat16)]
    cases += [(True, {None: 1.0, torch.bfloat16: 0.95}, None)]  # emulated: not 1.1x faster
    cases += [(True, {None: 1.0, torch.bfloat16: 2.0}, None), (False, {}, None)]
    for native, seconds, expected in cases:
        monkeypatch.setattr(device_module, "cpu_supports_bf16", lambda native=native: native)
        monkeypatch.setattr(
            device_module, "precision_seconds", lambda m, s, dtype, t=seconds: t[dtype]
        )
        with caplog.at_level(logging.INFO, logger="endodepth.learning.device"):
            assert resolve_autocast("auto", torch.device("cpu"), model, shape) is expected
        assert "autocast auto: " in caplog.text
        caplog.clear()


def test_precision_probe_times_a_copy_and_leaves_the_model_as_it_was() -> None:
    model = FCDenseNet(SMALL).train()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    seconds = precision_seconds(model, (2, 3, 16, 16), None)
    assert seconds > 0 and math.isfinite(seconds)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    assert all(p.grad is None for p in model.parameters())
    assert choose_cpu_autocast(model, (2, 3, 16, 16)) in (None, torch.bfloat16)


def test_autocast_context_runs_the_network_in_its_dtype() -> None:
    cpu = torch.device("cpu")
    assert isinstance(autocast_context(cpu, None), contextlib.nullcontext)
    layer = torch.nn.Linear(2, 2)
    with autocast_context(cpu, torch.bfloat16):
        assert layer(torch.zeros(1, 2)).dtype == torch.bfloat16
