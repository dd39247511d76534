"""The reference row no network should fall below: a constant depth, scored like a prediction.

    python bench/constant_depth.py --videos cadaver1 patient4

Scores a constant depth map for every registered frame of each video with the ``evaluate_sfm``
rule's computation (``sfm_evaluation``: per-frame depth scaling, eq. 6, or median scaling to
the SfM points) and prints the mean abs rel and delta < 1.25 per video and scaling. A method
whose SfM-based scores are near these has learned little beyond the scale.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from endodepth.evaluation.fold import sfm_evaluation
from endodepth.evaluation.prediction import PredictionOptions
from endodepth.training_data.sparse_video import load_sparse_video

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", nargs="+", default=["cadaver1"])
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    arguments = parser.parse_args()
    rows = []
    for name in arguments.videos:
        video = load_sparse_video(arguments.results / "videos" / name / "sparse")
        depth = np.ones((len(video), video.height, video.width), np.float32)
        table = sfm_evaluation(name, depth, video, PredictionOptions())
        table = table[table["metric"].isin(["abs_rel", "delta_1.25"])]
        means = table.groupby(["scaling", "metric"])["value"].mean().unstack("metric")
        rows.append(means.reset_index().assign(video=name))
    result = pd.concat(rows)[["video", "scaling", "abs_rel", "delta_1.25"]]
    print(result.to_csv(sep="\t", index=False, float_format="%.4f"), end="")


if __name__ == "__main__":
    main()
