"""CT-based evaluation of one test video: IMLOP registration of the landmark frames (Fig. 4)."""

import pandas as pd

from endodepth.evaluation.ct import CtOptions, read_surface, write_registered_clouds
from endodepth.evaluation.fold import ct_evaluation, load_truth_on_grid
from endodepth.evaluation.imlop import ImlopOptions
from endodepth.evaluation.prediction import load_predictions
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], f"CT-based evaluation of {snakemake.input.predictions}")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
grid = load_sparse_grid(snakemake.input.sparse)
truth = None
if snakemake.input.truth:
    truth = load_truth_on_grid(snakemake.input.truth[0], grid, video.frame_index)
table, results = ct_evaluation(
    snakemake.wildcards.video,
    predictions["depth"],
    video,
    grid,
    read_surface(snakemake.input.ct_surface, threads=snakemake.threads),
    pd.read_csv(snakemake.input.landmarks),
    CtOptions.from_config(snakemake.params.ct),
    ImlopOptions.from_config(snakemake.params.imlop),
    truth=truth,
)
if not results:
    raise ValueError(
        f"{snakemake.input.landmarks}: none of its frames was registered by SfM, so none has a "
        "prediction to register to the CT surface; pick landmarks in registered frames "
        f"(see results/videos/{snakemake.wildcards.video}/sparse/frames.parquet)"
    )
table.to_parquet(snakemake.output.table, index=False)
write_registered_clouds(snakemake.output.clouds, list(results), list(results.values()))
