"""Rule fuse: one test video's depths fused into a TSDF model and scored against CT."""

import logging

from endodepth.atomic import atomic_path, exclusive_job
from endodepth.evaluation.ct import read_landmarks, read_surface
from endodepth.evaluation.fusion import FusionOptions, fusion_evaluation, plot_fusion, write_mesh
from endodepth.evaluation.imlop import ImlopOptions
from endodepth.evaluation.prediction import load_predictions
from endodepth.rule_log import log_to
from endodepth.synthetic.truth import read_poses
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"fusion of {snakemake.input.predictions}")
with exclusive_job(snakemake.output.metrics):
    options = FusionOptions.from_config(snakemake.params.fusion)
    predictions = load_predictions(snakemake.input.predictions)
    video = load_sparse_video(snakemake.input.sparse)
    if video.segment_count > 1:
        # One fused model needs one world frame: the chosen SfM model's segment (0) only.
        in_segment = video.segment == 0
        logging.warning(
            "%d SfM segments; fusing segment 0 (%d of %d frames)",
            video.segment_count,
            in_segment.sum(),
            len(video),
        )
        video = video.frames(in_segment)
        predictions = {name: values[in_segment] for name, values in predictions.items()}
    true_cam_from_ct = None
    if snakemake.input.truth:
        _, true_cam_from_ct = read_poses(f"{snakemake.input.truth[0]}/poses.parquet")
        true_cam_from_ct = true_cam_from_ct[video.frame_index]
    surface = read_surface(snakemake.input.ct_surface, threads=snakemake.threads)
    outcome = fusion_evaluation(
        snakemake.wildcards.video,
        predictions["depth"],
        predictions["scale"],
        video,
        load_sparse_grid(snakemake.input.sparse),
        surface,
        read_landmarks(snakemake.input.landmarks),
        options,
        ImlopOptions.from_config(snakemake.params.imlop),
        true_cam_from_ct,
    )
    shown = f"fused_{options.scaling}"
    plot_fusion(snakemake.output.figure, outcome, shown, surface)
    write_mesh(snakemake.output.fused, outcome.models[shown])
    write_mesh(snakemake.output.reference, outcome.models["sfm_reference"])
    with atomic_path(snakemake.output.metrics) as table:
        outcome.table.to_csv(table, index=False)
