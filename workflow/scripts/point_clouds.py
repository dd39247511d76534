"""Coloured PLY point clouds of a video's predictions, scaled to SfM units (one file a frame)."""

import logging
from pathlib import Path

from endodepth.evaluation.prediction import load_predictions
from endodepth.inference import write_point_cloud
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_video

log_to(snakemake.log[0], f"point clouds of {snakemake.input.predictions}")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
folder = Path(snakemake.output[0])
folder.mkdir(parents=True)
for j, frame in enumerate(predictions["frame"]):
    depth = predictions["scale"][j] * predictions["depth"][j]
    write_point_cloud(folder / f"{frame:06d}.ply", depth, video.images[j], video.mask, video.K)
logging.info("wrote %d point clouds to %s", len(predictions["frame"]), folder)
