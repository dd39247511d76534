"""Dense ground-truth evaluation of one synthetic test video."""

import logging

import cv2  # noqa: F401  (before anything that may load pycolmap)

from endodepth.calibration import load_calibration
from endodepth.evaluation import Grid, dense_truth_evaluation, truth_to_training_grid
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
truth = read_truth(snakemake.input.truth)
true_depth = truth_to_training_grid(truth.depth[video.frame_index], grid)
table = dense_truth_evaluation(
    snakemake.wildcards.video,
    predictions["depth"],
    video,
    true_depth,
    max_depth_mm=snakemake.params.dense_truth["max_depth_mm"],
    epsilon=snakemake.params.prediction["epsilon"],
)
table.to_parquet(snakemake.output[0], index=False)
logging.info("scored %d frames", table["frame"].nunique())
