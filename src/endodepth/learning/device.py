"""Where the network runs and in which precision: the options ``device`` and ``autocast``.

Shared by training (:mod:`endodepth.learning.training`) and prediction
(``workflow/scripts/predict.py``), which both read the config's ``training.device``.

On a CPU, ``autocast: auto`` does not trust the CPU flags alone: oneDNN reports bf16 support on
AVX512-BW CPUs where it emulates bf16, and there bf16 is slower than float32 (issue 11: 7.4-7.9 s
against 4.9-5.4 s for a forward and backward of 16 images). :func:`choose_cpu_autocast` times
the network's own forward and backward in both precisions on a copy of it and takes the faster.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import time

import torch

from endodepth.learning.training_options import check_device_name

__all__ = [
    "BF16_MIN_SPEEDUP",
    "autocast_context",
    "choose_cpu_autocast",
    "cpu_supports_bf16",
    "precision_seconds",
    "resolve_autocast",
    "resolve_device",
]

log = logging.getLogger(__name__)

BF16_MIN_SPEEDUP = 1.1
"""bf16 is chosen on a CPU only when its step is at least this many times faster than float32's
(float32 is the more precise: a tie goes to it)."""


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; otherwise the named device (checked first)."""
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def cpu_supports_bf16() -> bool:
    """Whether oneDNN offers bf16 kernels on this CPU (native or, on AVX512-BW, emulated)."""
    return bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )


def precision_seconds(
    model: torch.nn.Module, shape: tuple[int, ...], dtype: torch.dtype | None, repeats: int = 2
) -> float:
    """Fastest of ``repeats`` forward and backward passes of a copy of ``model`` (after one
    untimed pass) on a random CPU input ``shape`` in ``dtype`` (None: float32)."""
    probe = copy.deepcopy(model).cpu().train()
    channels_last = next(probe.parameters()).is_contiguous(memory_format=torch.channels_last)
    images = torch.randn(shape, generator=torch.Generator().manual_seed(0))
    if channels_last and images.ndim == 4:
        images = images.contiguous(memory_format=torch.channels_last)
    fastest = float("inf")
    for index in range(repeats + 1):
        start = time.perf_counter()
        with autocast_context(torch.device("cpu"), dtype):
            output = probe(images)
        output.float().mean().backward()
        probe.zero_grad(set_to_none=True)
        if index:
            fastest = min(fastest, time.perf_counter() - start)
    return fastest


def choose_cpu_autocast(model: torch.nn.Module, shape: tuple[int, ...]) -> torch.dtype | None:
    """bf16 when oneDNN has bf16 kernels and a forward and backward of ``model`` on ``shape`` is
    at least :data:`BF16_MIN_SPEEDUP` times faster in bf16 than in float32; else None. Logs both
    times and the choice."""
    if not cpu_supports_bf16():
        log.info("autocast auto: float32 (oneDNN has no bf16 kernels on this CPU)")
        return None
    fp32 = precision_seconds(model, shape, None)
    bf16 = precision_seconds(model, shape, torch.bfloat16)
    chosen = torch.bfloat16 if fp32 >= BF16_MIN_SPEEDUP * bf16 else None
    log.info(
        "autocast auto: forward and backward of %s took %.3f s in float32, %.3f s in bf16 "
        "(%d threads): chose %s",
        tuple(shape),
        fp32,
        bf16,
        torch.get_num_threads(),
        "bf16" if chosen else f"float32 (bf16 not {BF16_MIN_SPEEDUP}x faster)",
    )
    return chosen


def resolve_autocast(
    name: str,
    device: torch.device,
    model: torch.nn.Module | None = None,
    shape: tuple[int, ...] | None = None,
) -> torch.dtype | None:
    """Autocast dtype of the network for option ``autocast``.

    ``off`` -> None; ``bf16`` and ``fp16`` as named; ``auto`` -> bf16 on a bf16 GPU, fp16 on an
    older GPU, on a CPU the faster of bf16 and float32 for ``model`` on inputs ``shape``
    (:func:`choose_cpu_autocast`, which needs both), None on other devices.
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
    if device.type != "cpu":
        return None
    if model is None or shape is None:
        raise ValueError("autocast auto on a CPU needs the model and input shape to time both")
    return choose_cpu_autocast(model, shape)


def autocast_context(
    device: torch.device, dtype: torch.dtype | None
) -> contextlib.AbstractContextManager:
    """``torch.autocast`` to ``dtype`` on ``device``; a no-op context when ``dtype`` is None."""
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)
