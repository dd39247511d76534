"""The study's training work in floating-point operations, for a time estimate where none is measured.

    python bench/study_flops.py                                  # config.yaml and paper.yaml
    python bench/study_flops.py --tflops 10 30 100               # hours at these effective rates
    python bench/study_flops.py --configs config/config.yaml --tflops 0.0356   # a CPU's measured rate

For each config: the FLOPs of one training pair's network pass (both frames of the Siamese pair
forward and backward through the FC-DenseNet at the config's resolution, counted by
``torch.utils.flop_counter``: convolutions and matrix products, multiply and add counted as two),
the pairs the study trains (``study.folds`` x the runs of ``study.methods`` and ``study.seeds`` x ``training.epochs`` x
``training.pairs_per_epoch``), their product, and the hours that takes at each effective rate of
``--tflops``. The layers and losses (2 % of a CPU step, docs/throughput.md) and the photometric
methods' pose network are not counted, so the hours are a lower bound at a given rate. A measured
rate is the GFLOPs per pair times the pairs/s of a training's log. Prints one TSV row per config
and rate.
"""

from __future__ import annotations

import argparse

import pandas as pd
import torch
import yaml
from fold import add_configs_option
from torch.utils.flop_counter import FlopCounterMode

from endodepth.learning.model import FCDenseNet, ModelOptions


def pair_flops(config: dict) -> int:
    """FLOPs of the network's forward and backward on the two frames of one training pair."""
    model = FCDenseNet(ModelOptions.from_config(config["model"]))
    frames = torch.rand(2, 3, config["sparse_data"]["height"], config["sparse_data"]["width"])
    with FlopCounterMode(display=False) as counter:
        model(frames).sum().backward()
    return counter.get_total_flops()


def study_pairs(config: dict) -> int:
    """Training pairs of every run of the config's study: each method on each fold, times its
    seeds (``study.seeds``, one for a method not named there)."""
    study, training = config["study"], config["training"]
    seeds = study.get("seeds", {})
    runs = len(study["folds"]) * sum(seeds.get(m, 1) for m in study["methods"])
    return runs * training["epochs"] * training["pairs_per_epoch"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_configs_option(parser)
    parser.add_argument("--tflops", nargs="+", type=float, default=[10.0, 30.0, 100.0])
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for path in args.configs:
        config = yaml.safe_load(path.read_text())
        flops, pairs = pair_flops(config), study_pairs(config)
        for rate in args.tflops:
            rows.append(
                {
                    "config": path.name,
                    "gflop_per_pair": round(flops / 1e9, 2),
                    "study_pairs": pairs,
                    "study_pflop": round(flops * pairs / 1e15, 1),
                    "effective_tflops": rate,
                    "hours": round(flops * pairs / (rate * 1e12) / 3600, 3),
                }
            )
    print(pd.DataFrame(rows).to_csv(sep="\t", index=False), end="")


if __name__ == "__main__":
    main()
