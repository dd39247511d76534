"""Dense ground-truth evaluation of one synthetic test video."""

import logging

from endodepth.atomic import atomic_path
from endodepth.evaluation.fold import DenseTruthOptions, dense_truth_evaluation, load_truth_on_grid
from endodepth.evaluation.prediction import PredictionOptions, load_predictions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"dense-truth evaluation of {snakemake.input.predictions}")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
grid = load_sparse_grid(snakemake.input.sparse)
true_depth, _ = load_truth_on_grid(snakemake.input.truth, grid, video.frame_index)
table = dense_truth_evaluation(
    snakemake.wildcards.video,
    predictions["depth"],
    video,
    true_depth,
    DenseTruthOptions.from_config(snakemake.params.dense_truth),
    PredictionOptions.from_config(snakemake.params.prediction),
)
with atomic_path(snakemake.output[0]) as path:
    table.to_parquet(path, index=False)
logging.info("scored %d frames", table["frame"].nunique())
