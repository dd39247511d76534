"""CT-based evaluation of one test video: IMLOP registration of the landmark frames (Fig. 4)."""

from endodepth.atomic import atomic_path, exclusive_job
from endodepth.evaluation.ct import (
    CtOptions,
    check_ct_units,
    read_landmarks,
    read_surface,
    write_registered_clouds,
)
from endodepth.evaluation.fold import ct_evaluation, load_truth_on_grid
from endodepth.evaluation.imlop import ImlopOptions
from endodepth.evaluation.prediction import load_predictions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"CT-based evaluation of {snakemake.input.predictions}")
with exclusive_job(snakemake.output.table):
    predictions = load_predictions(snakemake.input.predictions)
    video = load_sparse_video(snakemake.input.sparse)
    grid = load_sparse_grid(snakemake.input.sparse)
    truth = None
    if snakemake.input.truth:
        truth = load_truth_on_grid(snakemake.input.truth[0], grid, video.frame_index)
    options = CtOptions.from_config(snakemake.params.ct)
    surface = read_surface(snakemake.input.ct_surface, threads=snakemake.threads)
    landmarks = read_landmarks(snakemake.input.landmarks)
    check_ct_units(
        surface,
        landmarks[["x_mm", "y_mm", "z_mm"]].to_numpy(),
        snakemake.input.ct_surface,
        snakemake.input.landmarks,
        options.landmark_tolerance_mm,
    )
    table, results = ct_evaluation(
        snakemake.wildcards.video,
        predictions["depth"],
        video,
        grid,
        surface,
        landmarks,
        options,
        ImlopOptions.from_config(snakemake.params.imlop),
        truth=truth,
    )
    if not results:
        raise ValueError(
            f"{snakemake.input.landmarks}: none of its frames was registered by SfM, so none has a "
            "prediction to register to the CT surface; pick landmarks in registered frames "
            f"(see results/videos/{snakemake.wildcards.video}/sparse/frames.parquet)"
        )
    with atomic_path(snakemake.output.table) as path:
        table.to_parquet(path, index=False)
    write_registered_clouds(snakemake.output.clouds, list(results), list(results.values()))
