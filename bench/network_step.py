"""A forward and backward of the depth network alone, eager against ``torch.compile``.

    python bench/network_step.py [--threads 2] [--batch 16] [--repeats 5] [--no-compile]
                                 [--no-onednn]

The config's FC-DenseNet (``--config``, channels-last as the training builds it) on ``--batch``
random images of the training resolution (``sparse_data.height x width``), float32: the median
seconds of ``--repeats`` forward and backward passes (the mean output's gradient) after two
untimed ones, eager, then compiled (inductor; the first compiled call, which compiles, is
timed apart), then eager again, since the machine drifts. ``--no-onednn`` turns oneDNN off
(``torch.backends.mkldnn.enabled``) for the whole run: PyTorch's own convolutions and batch norm.
Run it on a new machine to see whether ``torch.compile`` or PyTorch's own kernels would pay
there (decision 013 measured both on this project's CPUs: they did not).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
import yaml

from endodepth.learning.model import FCDenseNet, ModelOptions

ROOT = Path(__file__).resolve().parents[1]


def pass_seconds(network: torch.nn.Module, images: torch.Tensor) -> float:
    start = time.perf_counter()
    network(images).mean().backward()
    return time.perf_counter() - start


def median_seconds(network: torch.nn.Module, images: torch.Tensor, repeats: int) -> float:
    return sorted(pass_seconds(network, images) for _ in range(repeats))[repeats // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("--no-onednn", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.backends.mkldnn.enabled = not args.no_onednn
    config = yaml.safe_load(args.config.read_text())
    torch.manual_seed(0)
    network = FCDenseNet(ModelOptions.from_config(config["model"]))
    network = network.to(memory_format=torch.channels_last)
    size = (args.batch, 3, config["sparse_data"]["height"], config["sparse_data"]["width"])
    images = torch.rand(size).contiguous(memory_format=torch.channels_last)
    for _ in range(2):
        pass_seconds(network, images)
    row = {"threads": args.threads, "onednn": not args.no_onednn, "images": list(size)}
    row["eager_s"] = median_seconds(network, images, args.repeats)
    if not args.no_compile:
        compiled = torch.compile(network)
        row["first_compiled_call_s"] = pass_seconds(compiled, images)
        row["compiled_s"] = median_seconds(compiled, images, args.repeats)
        row["eager_again_s"] = median_seconds(network, images, args.repeats)
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))


if __name__ == "__main__":
    main()
