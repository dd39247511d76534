"""CT-based evaluation of one test video: IMLOP registration of the landmark frames (Fig. 4)."""

import logging

import cv2  # noqa: F401  (before anything that may load pycolmap)
import numpy as np
import pandas as pd
import trimesh

from endodepth.calibration import load_calibration
from endodepth.evaluation import Grid, ct_evaluation, truth_to_training_grid
from endodepth.imlop import ImlopOptions, Surface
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
mesh = trimesh.load_mesh(snakemake.input.ct_surface, process=False)
if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
    raise ValueError(f"{snakemake.input.ct_surface}: not a triangle mesh (CT surface, mm)")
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
    Surface(np.asarray(mesh.vertices), np.asarray(mesh.faces), threads=snakemake.threads),
    pd.read_csv(snakemake.input.landmarks),
    n_points=ct["n_points"],
    seed=ct["seed"],
    options=ImlopOptions(**snakemake.params.imlop),
    truth=truth,
)
table.to_parquet(snakemake.output.table, index=False)
np.savez_compressed(
    snakemake.output.clouds,
    frame=np.array(sorted(results)),
    **{f"registered_{f}": r.registered for f, r in results.items()},
    **{f"pixels_{f}": r.pixels for f, r in results.items()},
)
