"""The SfM reference of Table I: one synthetic video's sparse SfM depth scored against its true
depth at the sparse points (method ``sfm``)."""

import logging

from endodepth.atomic import atomic_path
from endodepth.evaluation.fold import load_truth_on_grid, sfm_reference_evaluation
from endodepth.evaluation.prediction import PredictionOptions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"SfM reference of {snakemake.input.sparse}")
video = load_sparse_video(snakemake.input.sparse)
grid = load_sparse_grid(snakemake.input.sparse)
true_depth, _ = load_truth_on_grid(snakemake.input.truth, grid, video.frame_index)
table = sfm_reference_evaluation(
    snakemake.wildcards.video,
    video,
    true_depth,
    PredictionOptions.from_config(snakemake.params.prediction),
)
with atomic_path(snakemake.output[0]) as path:
    table.to_parquet(path, index=False)
logging.info("scored %d frames", table["frame"].nunique())
