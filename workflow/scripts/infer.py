"""Depth, 16-bit PNG, point clouds and preview video of every frame of one undistorted video."""

import logging

import torch

from endodepth.atomic import exclusive_job
from endodepth.inference import InferenceOptions, write_inference
from endodepth.learning.device import resolve_device
from endodepth.learning.model import load_model
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_data import SparseDataOptions
from endodepth.training_data.undistortion import read_undistorted

log_to(snakemake.log[0], f"inference on {snakemake.input.undistorted}")
with exclusive_job(snakemake.output[0]):
    torch.set_num_threads(snakemake.threads)
    device = resolve_device(snakemake.params.device)
    count = write_inference(
        snakemake.output[0],
        read_undistorted(snakemake.input.undistorted),
        load_model(snakemake.input.model, map_location=device),
        SparseDataOptions.from_config(snakemake.params.training_grid),
        InferenceOptions.from_config(snakemake.params.inference),
        device=str(device),
    )
    logging.info("wrote the depth of %d frames to %s", count, snakemake.output[0])
