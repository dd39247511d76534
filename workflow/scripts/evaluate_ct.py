"""CT-based evaluation of one test video: IMLOP registration of the landmark frames (Fig. 4)."""

import logging

import cv2  # noqa: F401  (before anything that may load pycolmap)
import pandas as pd

from endodepth.calibration import load_calibration
from endodepth.ct_evaluation import read_surface, write_registered_clouds
from endodepth.evaluation import Grid, ct_evaluation, truth_to_training_grid
from endodepth.imlop import ImlopOptions
from endodepth.prediction import load_predictions
from endodepth.sparse_video import load_sparse_video
from endodepth.synthetic.truth import read_truth
from endodepth.undistortion import read_undistorted

logging.basicConfig(filename=snakemake.log[0], level=logging.INFO, format="%(asctime)s %(message)s")
predictions = load_predictions(snakemake.input.predictions)
video = load_sparse_video(snakemake.input.sparse)
grid = Grid.of_video(
    load_calibration(snakemake.input.calibration),
    read_undistorted(snakemake.input.undistorted).K,
    video,
)
truth = None
if snakemake.input.truth:
    true = read_truth(snakemake.input.truth[0])
    truth = (
        truth_to_training_grid(true.depth[video.frame_index], grid),
        true.cam_from_world[video.frame_index],
    )
ct = snakemake.params.ct
table, results = ct_evaluation(
    snakemake.wildcards.video,
    predictions["depth"],
    video,
    grid,
    read_surface(snakemake.input.ct_surface, threads=snakemake.threads),
    pd.read_csv(snakemake.input.landmarks),
    n_points=ct["n_points"],
    seed=ct["seed"],
    options=ImlopOptions(**snakemake.params.imlop),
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
