"""Ground-truth evaluation of one synthetic test video: over the field of view (dense truth) and
at the sparse SfM points (sparse truth)."""

import logging

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.evaluation.fold import (
    DenseTruthOptions,
    dense_truth_evaluation,
    load_truth_on_grid,
    sparse_truth_evaluation,
)
from endodepth.evaluation.prediction import PredictionOptions, load_predictions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"dense-truth evaluation of {snakemake.input.predictions}")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
grid = load_sparse_grid(snakemake.input.sparse)
true_depth, _ = load_truth_on_grid(snakemake.input.truth, grid, video.frame_index)
name, depth = snakemake.wildcards.video, predictions["depth"]
prediction = PredictionOptions.from_config(snakemake.params.prediction)
dense_truth = DenseTruthOptions.from_config(snakemake.params.dense_truth)
table = pd.concat(
    [
        dense_truth_evaluation(name, depth, video, true_depth, dense_truth, prediction),
        sparse_truth_evaluation(name, depth, video, true_depth, prediction),
    ],
    ignore_index=True,
)
with atomic_path(snakemake.output[0]) as path:
    table.to_parquet(path, index=False)
logging.info("scored %d frames", table["frame"].nunique())
