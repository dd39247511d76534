"""The CT evaluation of one video's predictions with IMLOP option overrides: time, split, scores.

    python bench/experiments/ct_registration.py --results results --video cadaver1 \
        --predictions variants/base/cadaver1_predictions.npz [--set displacement_tol=0.01 ...]

Runs :func:`endodepth.evaluation.fold.ct_evaluation` (the ``evaluate_ct`` rule's computation)
on one thread for the video's landmark frames, once per ``--set`` group (``--set`` may repeat
within a group; ``--next`` starts another group; no ``--set``: the config's options), and prints
one JSON row each: seconds per registration, the share in the oriented match (closest points
and the search around them) and in the M step (from ``cProfile``), mean iterations, converged
share, and the mean residual and TRE (mm). The time is of a run without the profiler; the shares
come from a second, profiled run. Predictions of the validation subject come from
``bench/training_variants.py`` (``<out>/<video>_predictions.npz``); choose settings on it, not
on the reported test fold (docs/training.md, "Tuning protocol").
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from endodepth.evaluation.ct import CtOptions, read_landmarks, read_surface  # noqa: E402
from endodepth.evaluation.fold import ct_evaluation, load_truth_on_grid  # noqa: E402
from endodepth.evaluation.imlop import ImlopOptions  # noqa: E402
from endodepth.evaluation.prediction import load_predictions  # noqa: E402
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def cumulative_seconds(profile: cProfile.Profile, function: str) -> float:
    stats = pstats.Stats(profile).stats
    return sum(row[3] for (_, _, name), row in stats.items() if name == function)


def measure(results: Path, video: str, depth: np.ndarray, config: dict, overrides: dict) -> dict:
    sparse = results / "videos" / video / "sparse"
    frames = load_sparse_video(sparse)
    grid = load_sparse_grid(sparse)
    subject = results / "synthetic" / video
    truth = load_truth_on_grid(subject / "truth", grid, frames.frame_index)
    surface = read_surface(subject / "ct_surface.ply", threads=1)
    landmarks = read_landmarks(subject / "landmarks.csv")
    options = ImlopOptions.from_config(config["imlop"] | overrides)

    def evaluate() -> dict:
        _, registered = ct_evaluation(
            video,
            depth,
            frames,
            grid,
            surface,
            landmarks,
            CtOptions.from_config(config["evaluation"]["ct"]),
            options,
            truth=truth,
        )
        return registered

    start = time.perf_counter()
    registered = evaluate()
    seconds = time.perf_counter() - start
    profile = cProfile.Profile()
    profile.runcall(evaluate)
    outcomes = list(registered.values())
    total = cumulative_seconds(profile, "register")
    return overrides | {
        "video": video,
        "frames": len(outcomes),
        "seconds_per_registration": seconds / len(outcomes),
        "match_share": cumulative_seconds(profile, "oriented_match") / total,
        "m_step_share": cumulative_seconds(profile, "_m_step") / total,
        "iterations": float(np.mean([r.registration.iterations for r in outcomes])),
        "converged": float(np.mean([r.registration.converged for r in outcomes])),
        "residual_mm": float(np.mean([r.residual_mm for r in outcomes])),
        "tre_mm": float(np.mean([r.tre_mm for r in outcomes])),
    }


def ct_parser(description: str) -> argparse.ArgumentParser:
    """The arguments of the CT benches: results folder, video, its predictions, config."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--video", required=True)
    parser.add_argument("--predictions", type=Path, required=True)
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    return parser


def main() -> None:
    parser = ct_parser(__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--next", action="append_const", const="--next", dest="set")
    arguments = parser.parse_args()
    config = yaml.safe_load(arguments.config.read_text())
    depth = load_predictions(arguments.predictions)["depth"]
    groups = [{}]
    for item in arguments.set:
        if item == "--next":
            groups.append({})
        else:
            key, value = item.split("=", 1)
            groups[-1][key] = yaml.safe_load(value)
    for overrides in groups:
        row = measure(arguments.results, arguments.video, depth, config, overrides)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
