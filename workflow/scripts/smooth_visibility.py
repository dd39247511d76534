"""Rule smooth_visibility: smoothed visibility of one video's inlier points, within each SfM
segment."""

import logging

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import read_model
from endodepth.training_data.visibility import VisibilityOptions, smooth_segment_visibility

log_to(snakemake.log[0], f"visibility smoothing of {snakemake.input.model}")
model = read_model(snakemake.input.model)
points = pd.read_parquet(snakemake.input.points)
inliers = points.loc[points["inlier"], "point"]
observed = model.observations[model.observations["point"].isin(inliers)]
visibility = smooth_segment_visibility(
    observed, model.segment, VisibilityOptions.from_config(snakemake.params.visibility)
)
visibility.insert(1, "frame", model.frame_index[visibility["frame_pos"].to_numpy()])
with atomic_path(snakemake.output[0]) as table:
    visibility.to_parquet(table, index=False)
logging.info("%d observations smoothed to %d", len(observed), len(visibility))
