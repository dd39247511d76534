"""Train one fold with config overrides and score the model against the dense synthetic truth.

    python bench/training_variants.py --out /tmp/variants/clip1 --set grad_clip_norm=1.0
    python bench/training_variants.py --out /tmp/variants/clip10 --set grad_clip_norm=10 \
        --set epochs=12

Runs ``endodepth.learning.training.train`` on the sparse data of the default fold (the workflow's
``results/videos/{video}/sparse`` folders, so run it after the sparse_data stage) with the
``training`` section of ``--config`` updated by each ``--set key=value`` (YAML values), one
torch thread and data prepared in the training process. Then predicts the test video and prints
the validation loss of every epoch and the dense-truth metrics of both scalings (the
``evaluate_dense_truth`` rule's numbers). Used for the choices in docs/training.md.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import pandas as pd
import torch
import yaml
from fold import ROOT, first_fold, sparse_folders, video_sheet

from endodepth.evaluation.fold import DenseTruthOptions, dense_truth_evaluation, load_truth_on_grid
from endodepth.evaluation.prediction import PredictionOptions, load_predictions, predict_video
from endodepth.learning.model import ModelOptions, load_model
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video


def dense_truth_scores(model_path: Path, row: pd.Series, out: Path) -> pd.Series:
    video_folder = ROOT / "results" / "videos" / row["video"]
    video = load_sparse_video(video_folder / "sparse")
    predictions = out / "predictions.npz"
    predict_video(load_model(model_path), video, predictions, PredictionOptions(), device="cpu")
    grid = load_sparse_grid(video_folder / "sparse")
    true_depth, _ = load_truth_on_grid(ROOT / row["truth"], grid, video.frame_index)
    table = dense_truth_evaluation(
        row["video"],
        load_predictions(predictions)["depth"],
        video,
        true_depth,
        DenseTruthOptions(),
        PredictionOptions(),
    )
    return table.groupby(["scaling", "metric"])["value"].mean()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    parser.add_argument("--out", type=Path, required=True, help="folder for model and curves")
    parser.add_argument("--set", action="append", default=[], help="training key=value")
    arguments = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    torch.set_num_threads(1)
    config = yaml.safe_load(arguments.config.read_text())
    settings = config["training"] | {"num_workers": 0}
    for item in arguments.set:
        key, value = item.split("=", 1)
        settings[key] = yaml.safe_load(value)
    fold = first_fold(config)
    outputs = TrainingOutputs.in_folder(arguments.out)
    train(
        TrainingOptions.from_config(settings),
        ModelOptions.from_config(config["model"]),
        sparse_folders(fold.training),
        sparse_folders(fold.validation),
        outputs,
    )
    curves = pd.read_csv(outputs.curves_csv)
    print("val_loss by epoch:", " ".join(f"{value:.3f}" for value in curves["val_loss"]))
    test_row = video_sheet(config).loc[fold.test[0]]
    print(dense_truth_scores(outputs.model, test_row, arguments.out).round(4).to_string())


if __name__ == "__main__":
    main()
