"""Where a training step's seconds go: data, network forward, layers and losses, backward, step.

    python bench/experiments/training_profile.py            # fp32 and bf16, default config
    python bench/experiments/training_profile.py --set model.first_channels=24 \
        --set training.batch_size=16

Builds the default fold's training step as ``bench/training_step.py`` does (the workflow's sparse
folders under ``--root`` when they exist, otherwise generated videos of the config's resolution), then times
``--steps`` steps after ``--warmup`` per precision (``--precisions``, default ``fp32 bf16``) and
prints one TSV row each: seconds per step split into ``data`` (the loader), ``network`` (the
FC-DenseNet forward of both frames, measured by hooks on the model), ``losses`` (the rest of the
forward: Depth Scaling, Flow from Depth, Depth Warping, SFL, DCL), ``backward`` and ``step``
(clipping and SGD, `sgd`), with the whole step (`step_s`) and pairs/s. ``--set section.key=value`` (YAML values) overrides the config,
e.g. to compare network sizes. ``--operators N`` also records the timed steps with
``torch.profiler`` and prints, per precision, the N operators with the most self CPU time and
their share of it (the profiler slows the steps a little; the TSV row is then of profiled steps).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd
import torch
import yaml

from endodepth.learning.device import autocast_context
from endodepth.learning.model import FCDenseNet, ModelOptions, parameter_count
from endodepth.learning.objectives import SiameseLoss
from endodepth.learning.pairs import EpochSampler, PairDataset, make_loader
from endodepth.learning.training import TrainingOptions, make_optimizer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/, for its modules (README.md)
from fold import add_root_option, with_overrides  # noqa: E402
from training_step import fold_videos  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}


class NetworkTimer:
    """Forward hooks on the network that add up the seconds spent inside it."""

    def __init__(self, model: torch.nn.Module) -> None:
        self.seconds = 0.0
        self._start = 0.0
        model.register_forward_pre_hook(self._enter)
        model.register_forward_hook(self._leave)

    def _enter(self, *_) -> None:
        self._start = time.perf_counter()

    def _leave(self, *_) -> None:
        self.seconds += time.perf_counter() - self._start


def operator_shares(recorder: torch.profiler.profile, count: int) -> pd.DataFrame:
    """The ``count`` operators with the most self CPU time, with their share of the total."""
    events = [(e.key, e.self_cpu_time_total, e.count) for e in recorder.key_averages()]
    table = pd.DataFrame(events, columns=["operator", "self_us", "calls"])
    table["share"] = table["self_us"] / table["self_us"].sum()
    table["self_s"] = table["self_us"] / 1e6
    top = table.sort_values("self_us", ascending=False).head(count)
    return top[["operator", "calls", "self_s", "share"]]


def profile(
    config: dict, precision: str, steps: int, warmup: int, operators: int = 0, root: Path = ROOT
) -> tuple[dict, pd.DataFrame | None]:
    options = TrainingOptions.from_config(config["training"])
    model_options = ModelOptions.from_config(config["model"])
    videos, source = fold_videos(config, root)
    dataset = PairDataset(
        videos, options.frame_interval, options.min_points, options.seed, options.augment
    )
    torch.manual_seed(options.seed)
    model = FCDenseNet(model_options)
    if options.channels_last:
        model = model.to(memory_format=torch.channels_last)
    siamese = SiameseLoss(model, options).train()
    optimizer, _ = make_optimizer(siamese, options)
    timer = NetworkTimer(model)
    loader = make_loader(
        dataset, EpochSampler((steps + warmup) * options.batch_size), options.batch_size,
        options.num_workers, False,
    )  # fmt: skip
    autocast = autocast_context(torch.device("cpu"), PRECISIONS[precision])
    totals = dict.fromkeys(["data", "network", "losses", "backward", "sgd"], 0.0)
    batches = iter(loader)
    activities = [torch.profiler.ProfilerActivity.CPU]
    recorder = torch.profiler.profile(activities=activities) if operators else None
    for index in range(steps + warmup):
        if recorder is not None and index == warmup:
            recorder.start()
        timer.seconds = 0.0
        t0 = time.perf_counter()
        batch = next(batches)
        t1 = time.perf_counter()
        sfl, dcl = siamese(batch, autocast)
        loss = options.lambda_1 * sfl.mean() + options.lambda_2_after * dcl.mean()
        t2 = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(model.parameters(), options.grad_clip_norm)
        optimizer.step()
        t4 = time.perf_counter()
        if index >= warmup:
            totals["data"] += t1 - t0
            totals["network"] += timer.seconds
            totals["losses"] += t2 - t1 - timer.seconds
            totals["backward"] += t3 - t2
            totals["sgd"] += t4 - t3
    seconds = sum(totals.values())
    row = (
        {"precision": precision, "data": source, "threads": torch.get_num_threads()}
        | {"parameters": parameter_count(model), "batch_size": options.batch_size}
        | {f"{name}_s": value / steps for name, value in totals.items()}
        | {"step_s": seconds / steps, "pairs_per_s": steps * options.batch_size / seconds}
    )
    if recorder is None:
        return row, None
    recorder.stop()
    return row, operator_shares(recorder, operators)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_root_option(parser)
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    parser.add_argument("--set", action="append", default=[], help="section.key=value")
    parser.add_argument(
        "--precisions", nargs="+", choices=sorted(PRECISIONS), default=["fp32", "bf16"]
    )
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--operators", type=int, default=0, help="top N operators (profiler)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = with_overrides(yaml.safe_load(args.config.read_text()), args.set)
    results = [
        profile(config, precision, args.steps, args.warmup, args.operators, args.root)
        for precision in args.precisions
    ]
    rows = [row for row, _ in results]
    print(pd.DataFrame(rows).to_csv(sep="\t", index=False, float_format="%.4g"), end="")
    for precision, (_, shares) in zip(args.precisions, results, strict=True):
        if shares is not None:
            print(f"\n{precision}: operators by self CPU time")
            print(shares.to_csv(sep="\t", index=False, float_format="%.3g"), end="")


if __name__ == "__main__":
    main()
