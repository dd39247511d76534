"""Rule filter_points: the points table of one video with per-filter inlier flags."""

import logging

from endodepth.atomic import atomic_path, exclusive_job
from endodepth.rule_log import log_to
from endodepth.training_data.point_filter import PointFilterOptions, filter_points
from endodepth.training_data.sfm import read_model
from endodepth.training_data.undistortion import read_undistorted

log_to(snakemake.log[0], f"point filtering of {snakemake.input.model}")
with exclusive_job(snakemake.output[0]):
    model = read_model(snakemake.input.model)
    undistorted = read_undistorted(snakemake.input.undistorted)
    points = filter_points(
        model,
        PointFilterOptions.from_config(snakemake.params.filter_points),
        read_image=undistorted.read_image,
    )
    with atomic_path(snakemake.output[0]) as table:
        points.to_parquet(table, index=False)
    flags = points.filter(like="inlier").mean()
    logging.info("%d points; inlier fractions: %s", len(points), flags.round(4).to_dict())
