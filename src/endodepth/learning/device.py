"""Where the network runs and in which precision: the options ``device`` and ``autocast``.

Shared by training (:mod:`endodepth.learning.training`) and prediction
(``workflow/scripts/predict.py``), which both read the config's ``training.device``.
"""

from __future__ import annotations

import contextlib

import torch

from endodepth.learning.training_options import check_device_name

__all__ = [
    "autocast_context",
    "cpu_supports_bf16",
    "resolve_autocast",
    "resolve_device",
]


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; otherwise the named device (checked first)."""
    check_device_name(name)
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


def autocast_context(
    device: torch.device, dtype: torch.dtype | None
) -> contextlib.AbstractContextManager:
    """``torch.autocast`` to ``dtype`` on ``device``; a no-op context when ``dtype`` is None."""
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)
