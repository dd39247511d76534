"""SfM-based evaluation of one test video (paper, Table I)."""

import logging

from endodepth.atomic import atomic_path
from endodepth.evaluation.fold import sfm_evaluation
from endodepth.evaluation.prediction import PredictionOptions, load_predictions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_video

log_to(snakemake.log[0], f"SfM-based evaluation of {snakemake.input.predictions}")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
table = sfm_evaluation(
    snakemake.wildcards.video,
    predictions["depth"],
    video,
    PredictionOptions.from_config(snakemake.params.prediction),
)
with atomic_path(snakemake.output[0]) as path:
    table.to_parquet(path, index=False)
logging.info("scored %d frames", table["frame"].nunique())
