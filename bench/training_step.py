"""Benchmark of the full training step: pairs per second and the share of time waiting for data.

    python bench/training_step.py                      # default and paper config
    python bench/training_step.py --configs config/config.yaml --steps 20
    python bench/training_step.py --configs config/config.yaml --autocast off   # force float32
    python bench/training_step.py --configs config/config.yaml --method photometric-ssim
    python bench/training_step.py --configs config/config.yaml --batch-parts 1 null 1 null  # alternating
    python bench/training_step.py --configs config/config.yaml --set training.batch_size=16
    python bench/training_step.py --root .test --configs .test/config/config.yaml --steps 2

For each config it builds the fold's training data loader (DataLoader workers as configured),
the network, layers, losses and optimizer exactly as training does, runs ``--warmup`` steps,
then times ``--steps`` steps of the training loop (fetch batch, forward both frames, losses,
backward, clipping, SGD step), once per ``--batch-parts`` value (``auto``: the config's;
``null``: one part per thread), one after the other in one run. Data: the fold's sparse
folders (``results/videos/{video}/sparse`` under ``--root``, the workflow's working directory,
default the repository root) when they exist at the config's resolution, otherwise generated
videos of that resolution (``endodepth.synthetic.surface_scene``). Prints one TSV row per
config and value.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import pandas as pd
import torch
import yaml
from fold import (
    ROOT,
    add_configs_option,
    add_root_option,
    first_fold,
    sparse_folders,
    with_overrides,
)

from endodepth.learning.batch_parts import BatchParts, intra_op_threads, part_shape
from endodepth.learning.device import resolve_autocast, resolve_device
from endodepth.learning.model import FCDenseNet, ModelOptions, parameter_count
from endodepth.learning.objectives import make_objective
from endodepth.learning.pairs import EpochSampler, PairDataset, make_loader
from endodepth.learning.training import (
    TrainingOptions,
    make_optimizer,
    process_batch,
    use_batch_parts,
)
from endodepth.synthetic.surface_scene import make_video, surface_mesh
from endodepth.training_data.sparse_video import SparseVideo, load_sparse_video


def fold_videos(config: dict, root: Path = ROOT) -> tuple[list[SparseVideo], str]:
    """The first fold's training videos at the config's resolution, and where they came from
    (``root``: the workflow's working directory)."""
    height, width = config["sparse_data"]["height"], config["sparse_data"]["width"]
    folders = sparse_folders(first_fold(config, root).training, root)
    if all(f.is_dir() for f in folders):
        videos = [load_sparse_video(f) for f in folders]
        if all((v.height, v.width) == (height, width) for v in videos):
            return videos, "results/videos/*/sparse"
    scene = surface_mesh()
    videos = [
        make_video(100, height, width, n_points=4000, seed=i, scene=scene)[0]
        for i in range(len(folders))
    ]
    return videos, f"generated {height}x{width}"


def benchmark(
    config_path: Path,
    steps: int,
    warmup: int,
    autocast: str | None = None,
    method: str = "sfl+dcl",
    batch_parts: str = "auto",
    settings: tuple[str, ...] = (),
    root: Path = ROOT,
) -> dict:
    config = with_overrides(yaml.safe_load(config_path.read_text()), list(settings))
    for section, keys in config.get("methods", {}).get(method, {}).items():
        config[section] |= keys
    if autocast:
        config["training"]["autocast"] = autocast
    if batch_parts != "auto":
        config["training"]["batch_parts"] = None if batch_parts == "null" else int(batch_parts)
    options = TrainingOptions.from_config(config["training"])
    model_config = ModelOptions.from_config(config["model"])
    videos, source = fold_videos(config, root)
    dataset = PairDataset(
        videos,
        options.frame_interval,
        options.min_points,
        options.seed,
        options.augment,
        targets=options.objective == "photometric",
    )
    device = resolve_device(options.device)
    torch.manual_seed(options.seed)
    model = FCDenseNet(model_config).to(device)
    if options.channels_last:
        model = model.to(memory_format=torch.channels_last)
    objective = make_objective(model, options).to(device).train()
    optimizer, scheduler = make_optimizer(objective, options)
    part_count, part_threads = use_batch_parts(options, device)
    parts = BatchParts(objective, part_count)
    shape = part_shape(options.batch_size, part_count, videos[0].height, videos[0].width)
    with intra_op_threads(part_threads):
        dtype = resolve_autocast(options.autocast, device, model, shape)
        times = time_steps(parts, optimizer, scheduler, options, dataset, dtype, steps, warmup)
    return {
        "config": shown_path(config_path),
        "method": method,
        "data": source,
        "device": str(device),
        "autocast": str(dtype).removeprefix("torch.") if dtype else "off",
        "batch_parts": part_count,
        "threads_per_part": part_threads,
        "parameters": parameter_count(model),
        "batch_size": options.batch_size,
        "steps": steps,
    } | times


def shown_path(path: Path) -> str:
    """``path`` relative to the repository root where it is inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def time_steps(
    parts: BatchParts,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    options: TrainingOptions,
    dataset: PairDataset,
    dtype: torch.dtype | None,
    steps: int,
    warmup: int,
) -> dict:
    """``warmup`` then ``steps`` timed steps of the training loop, as the trainer runs them."""
    device = parts.parameters[0].device
    scaler = torch.amp.GradScaler(device.type, enabled=dtype == torch.float16)
    sampler = EpochSampler((steps + warmup) * options.batch_size)
    loader = make_loader(
        dataset, sampler, options.batch_size, options.num_workers, device.type == "cuda"
    )
    wait, step_times = [], []
    batches = iter(loader)
    for step in range(steps + warmup):
        start = time.perf_counter()
        batch = next(batches)
        fetched = time.perf_counter()
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        weights = parts.replicas[0].weights(0)
        process_batch(parts, batch, optimizer, scaler, options, weights, dtype)
        scheduler.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if step >= warmup:
            wait.append(fetched - start)
            step_times.append(time.perf_counter() - start)
    total = sum(step_times)
    return {
        "seconds_per_step": total / steps,
        "pairs_per_s": steps * options.batch_size / total,
        "data_wait_share": sum(wait) / total,
        "max_wait_s": max(wait),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_configs_option(parser)
    add_root_option(parser)
    parser.add_argument("--steps", type=int, default=10, help="timed steps per config")
    parser.add_argument("--paper-steps", type=int, default=2, help="timed steps for paper.yaml")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--autocast", choices=["auto", "off", "bf16"], help="instead of the config's autocast"
    )
    parser.add_argument("--method", default="sfl+dcl", help="a method of the config's `methods`")
    parser.add_argument("--set", action="append", default=[], help="section.key=value")
    parser.add_argument(
        "--batch-parts",
        nargs="+",
        default=["auto"],
        help="batch_parts values to time one after the other (auto: the config's; null: one per thread)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(args.threads)
    rows = []
    for path in args.configs:
        path = path.resolve()
        steps = args.paper_steps if path.name == "paper.yaml" else args.steps
        for parts in args.batch_parts:
            row = benchmark(
                path, steps, args.warmup, args.autocast, args.method, parts, args.set, args.root
            )
            rows.append(row | {"set": " ".join(args.set)})
            table = pd.DataFrame(rows[-1:]).to_csv(sep="\t", index=False, header=len(rows) == 1)
            print(table, end="")
    slow = [row["config"] for row in rows if row["data_wait_share"] >= 0.1]
    if slow:
        sys.exit(f"data waiting is 10 % or more of the step for {slow}: raise num_workers")


if __name__ == "__main__":
    main()
