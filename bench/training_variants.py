"""Train a development fold with config overrides and score it on its development subjects.

    python bench/training_variants.py --out variants/base
    python bench/training_variants.py --out variants/dev3 --test dev3
    python bench/training_variants.py --out variants/e20 --set training.epochs=20
    python bench/training_variants.py --out variants/c24 --set model.first_channels=24
    python bench/training_variants.py --out variants/ssim --method photometric-ssim \
        --set training.lr_max=3.0e-4
    python bench/training_variants.py --root .test --test c1 --out variants/test  # .test's run

Runs ``endodepth.learning.training.train`` on the sparse data of the fold of ``--test`` (a
development subject, default dev1: its training videos are the sheet's training videos, its
validation subject the config's; the workflow's ``results/videos/{video}/sparse`` folders under
``--root``, the workflow's working directory (default: the repository root, with
``config/config.yaml`` unless ``--config`` names another), so run it after the sparse_data
stage),
the training and model sections of ``--method`` (a key of the config's ``methods``), with each
``--set section.key=value`` (sections ``training`` and ``model``, YAML values), on
``--threads`` torch threads. Then predicts the fold's **validation** videos and prints one TSV
row: the options set, the wall time and pairs/s of training, the best epoch's validation loss,
and the test and validation videos' SfM-based (depth scaling, eq. 6) and dense-truth (median
scaling) abs rel and delta < 1.25, the numbers of the ``evaluate_sfm`` and
``evaluate_dense_truth`` rules. A test patient is refused unless ``--final-evaluation`` is
given: settings are chosen on development data (docs/protocol.md); the development study
(``config/development.yaml``) compares candidates over all development folds.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import pandas as pd
import torch
import yaml
from fold import (
    add_final_evaluation_option,
    add_root_option,
    development_only,
    sparse_folders,
    video_sheet,
    with_overrides,
)

from endodepth.evaluation.fold import (
    DenseTruthOptions,
    dense_truth_evaluation,
    load_truth_on_grid,
    sfm_evaluation,
)
from endodepth.evaluation.prediction import PredictionOptions, load_predictions, predict_video
from endodepth.folds import fold_videos
from endodepth.learning.model import ModelOptions, load_model
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video


def validation_scores(model_path: Path, video_name: str, truth: str, out: Path, root: Path) -> dict:
    """SfM-based and dense-truth means of one validation video (``root``: the workflow's
    working directory)."""
    (folder,) = sparse_folders([video_name], root)
    video = load_sparse_video(folder)
    predictions = out / f"{video_name}_predictions.npz"
    prediction = PredictionOptions()
    predict_video(load_model(model_path), video, predictions, prediction, device="cpu")
    depth = load_predictions(predictions)["depth"]
    sfm = sfm_evaluation(video_name, depth, video, prediction)
    sfm = sfm[sfm["scaling"] == "depth_scaling"].groupby("metric")["value"].mean()
    scores = {"sfm_abs_rel": sfm["abs_rel"], "sfm_delta_1.25": sfm["delta_1.25"]}
    if isinstance(truth, str) and truth:
        true_depth, _ = load_truth_on_grid(
            root / truth, load_sparse_grid(folder), video.frame_index
        )
        dense = dense_truth_evaluation(
            video_name, depth, video, true_depth, DenseTruthOptions(), prediction
        )
        dense = dense[dense["scaling"] == "median"].groupby("metric")["value"].mean()
        scores |= {"dense_abs_rel": dense["abs_rel"], "dense_delta_1.25": dense["delta_1.25"]}
    return {f"{video_name}_{key}": value for key, value in scores.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_root_option(parser)
    parser.add_argument("--config", type=Path, help="default: ROOT/config/config.yaml")
    parser.add_argument("--out", type=Path, required=True, help="folder for model and curves")
    parser.add_argument("--set", action="append", default=[], help="section.key=value")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--method", default="sfl+dcl", help="a method of the config's `methods`")
    parser.add_argument("--test", default="dev1", help="the fold's test subject")
    add_final_evaluation_option(parser)
    arguments = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    torch.set_num_threads(arguments.threads)
    root = arguments.root
    config = yaml.safe_load((arguments.config or root / "config" / "config.yaml").read_text())
    for section, keys in config.get("methods", {})[arguments.method].items():
        config[section] |= keys
    config = with_overrides(config, arguments.set)
    options = TrainingOptions.from_config(config["training"])
    development_only(config, [arguments.test], arguments.final_evaluation, root)
    fold = fold_videos(video_sheet(config, root), arguments.test, config["folds"]["validation"])
    outputs = TrainingOutputs.in_folder(arguments.out)
    start = time.perf_counter()
    curves = train(
        options,
        ModelOptions.from_config(config["model"]),
        sparse_folders(fold.training, root),
        sparse_folders(fold.validation, root),
        outputs,
    )
    seconds = time.perf_counter() - start
    row = {
        "method": arguments.method,
        "set": " ".join(arguments.set) or "(config)",
        "train_s": round(seconds, 1),
    }
    train_seconds = (options.pairs_per_epoch / curves["pairs_per_s"]).sum()
    row["pairs_per_s"] = len(curves) * options.pairs_per_epoch / train_seconds
    row["data_wait_share"] = curves["data_wait_share"].mean()
    row["best_val_loss"] = curves["val_loss"].min()
    sheet = video_sheet(config, root)
    for name in [*fold.test, *fold.validation]:
        truth = sheet.loc[name, "truth"]
        row |= validation_scores(outputs.model, name, truth, arguments.out, root)
    print(pd.DataFrame([row]).to_csv(sep="\t", index=False, float_format="%.4g"), end="")


if __name__ == "__main__":
    main()
