"""Predict the depth of every registered frame of one video with a fold's model."""

import torch

from endodepth.atomic import exclusive_job
from endodepth.evaluation.prediction import PredictionOptions, predict_video
from endodepth.learning.device import resolve_device
from endodepth.learning.model import load_model
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_video

log_to(snakemake.log[0], f"prediction of {snakemake.input.sparse}")
with exclusive_job(snakemake.output[0]):
    torch.set_num_threads(snakemake.threads)
    device = resolve_device(snakemake.params.device)
    predict_video(
        load_model(snakemake.input.model, map_location=device),
        load_sparse_video(snakemake.input.sparse),
        snakemake.output[0],
        PredictionOptions.from_config(snakemake.params.prediction),
        device=str(device),
    )
