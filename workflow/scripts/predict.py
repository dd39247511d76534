"""Predict the depth of every registered frame of one video with a fold's model."""

import torch

from endodepth.evaluation.prediction import predict_video
from endodepth.learning.model import load_model
from endodepth.learning.training import resolve_device
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_video

log_to(snakemake.log[0])
torch.set_num_threads(snakemake.threads)
options = snakemake.params.prediction
device = resolve_device(snakemake.params.device)
predict_video(
    load_model(snakemake.input.model, map_location=device),
    load_sparse_video(snakemake.input.sparse),
    snakemake.output[0],
    batch_size=options["batch_size"],
    device=str(device),
    epsilon=options["epsilon"],
    min_relative_depth=options["min_relative_depth"],
)
