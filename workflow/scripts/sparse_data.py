"""Rule sparse_data: the sparse-form training data and statistics of one video."""

import logging

import pandas as pd

from endodepth.atomic import atomic_path, exclusive_job
from endodepth.learning.model import size_divisor
from endodepth.rule_log import log_to
from endodepth.training_data.calibration import load_calibration
from endodepth.training_data.sfm import read_model
from endodepth.training_data.sparse_data import (
    SparseDataOptions,
    build_sparse_video,
    network_grid,
    sparse_statistics,
)
from endodepth.training_data.sparse_video import save_sparse_grid, save_sparse_video
from endodepth.training_data.undistortion import read_undistorted

log_to(snakemake.log[0], f"sparse data of {snakemake.input.model}")
with exclusive_job(snakemake.output.sparse):
    options = SparseDataOptions.from_config(snakemake.params.sparse_data)
    undistorted = read_undistorted(snakemake.input.undistorted)
    model = read_model(snakemake.input.model)
    points = pd.read_parquet(snakemake.input.points)
    fov_mask = undistorted.mask()
    video = build_sparse_video(
        read_image=lambda j: undistorted.read_image(model.image_names[j]),
        fov_mask=fov_mask,
        K=model.K,
        frame_index=model.frame_index,
        cam_from_world=model.cam_from_world,
        points=points[points["inlier"]],
        visibility=pd.read_parquet(snakemake.input.visibility),
        options=options,
        divisor=size_divisor(snakemake.params.down_blocks),
        segment=model.segment,
    )
    grid = network_grid(
        load_calibration(snakemake.input.calibration).camera,
        undistorted.camera(),
        fov_mask,
        options.height,
        options.width,
        network_K=video.K,
    )
    with atomic_path(snakemake.output.sparse) as folder:
        save_sparse_video(folder, video)
        save_sparse_grid(folder, grid)
    stats = sparse_statistics(video, sfm_points=len(model.points))
    stats = {"video": snakemake.wildcards.video, **stats}
    with atomic_path(snakemake.output.stats) as table:
        pd.DataFrame([stats]).to_csv(table, sep="\t", index=False)
    logging.info("%s", stats)
