"""Rule sparse_data: the sparse-form training data and statistics of one video."""

import logging

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import read_model
from endodepth.training_data.sparse_data import build_sparse_video, sparse_statistics
from endodepth.training_data.sparse_video import save_sparse_video
from endodepth.training_data.undistortion import read_undistorted

log_to(snakemake.log[0])
settings = snakemake.params.sparse_data
try:
    undistorted = read_undistorted(snakemake.input.undistorted)
    model = read_model(snakemake.input.model)
    points = pd.read_parquet(snakemake.input.points)
    video = build_sparse_video(
        read_image=lambda j: undistorted.read_image(model.image_names[j]),
        fov_mask=undistorted.mask(),
        K=model.K,
        frame_index=model.frame_index,
        cam_from_world=model.cam_from_world,
        points=points[points["inlier"]],
        visibility=pd.read_parquet(snakemake.input.visibility),
        height=settings["height"],
        width=settings["width"],
        soft_mask=settings["soft_mask"],
        count=settings["count"],
    )
    with atomic_path(snakemake.output.sparse) as folder:
        save_sparse_video(folder, video)
    stats = sparse_statistics(video, sfm_points=len(model.points))
    stats = {"video": snakemake.wildcards.video, **stats}
    with atomic_path(snakemake.output.stats) as table:
        pd.DataFrame([stats]).to_csv(table, sep="\t", index=False)
    logging.info("%s", stats)
except Exception:
    logging.exception("sparse data of %s failed", snakemake.input.model)
    raise
