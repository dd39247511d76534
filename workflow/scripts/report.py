"""Report across folds: Markdown tables and PNG figures under results/report/."""

import logging
from pathlib import Path

import cv2  # noqa: F401  (before anything that may load pycolmap)
import numpy as np
import pandas as pd
import trimesh

from endodepth.evaluation.fold import load_truth_on_grid
from endodepth.evaluation.prediction import load_predictions
from endodepth.evaluation.report import (
    FoldFiles,
    ct_residual_boxplot,
    metrics_tables,
    qualitative_figure,
    training_curves_figure,
    training_data_tables,
)
from endodepth.rule_log import log_to
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

log_to(snakemake.log[0], "report")
inputs, params = snakemake.input, snakemake.params
folds = [
    FoldFiles(f"fold_{p}", Path(s), Path(f), Path(c))
    for p, s, f, c in zip(
        params.folds, inputs.summaries, inputs.per_frame, inputs.curves, strict=True
    )
]


def qualitative_row(patient, video_name, predictions_path, sparse_path, per_frame_path):
    predictions = load_predictions(predictions_path)
    video = load_sparse_video(sparse_path)
    frames = pd.read_parquet(per_frame_path)
    j, scale, registered, surface = len(video) // 2, None, None, None
    if f"ct_clouds_{patient}" in inputs.keys():
        with np.load(inputs[f"ct_clouds_{patient}"]) as clouds:
            if len(clouds["frame"]):
                frame = int(clouds["frame"][0])
                j = int(np.flatnonzero(video.frame_index == frame)[0])
                registered = clouds["registered"][0]
        if registered is not None:
            ct = frames[(frames["evaluation"] == "ct") & (frames["frame"] == frame)]
            scale = float(ct.loc[ct["metric"] == "scale", "value"].iloc[0])
            vertices = np.asarray(trimesh.load_mesh(inputs[f"ct_surface_{patient}"]).vertices)
            low, high = registered.min(0) - 2.0, registered.max(0) + 2.0
            near = vertices[np.all((vertices > low) & (vertices < high), axis=1)]
            surface = near[:: max(1, len(near) // 20000)]
    if scale is None:
        scale = float(predictions["scale"][j])
    true_depth = None
    if f"truth_{patient}" in inputs.keys():
        grid = load_sparse_grid(sparse_path)
        truth_folder = inputs[f"truth_{patient}"]
        true_depth = load_truth_on_grid(truth_folder, grid, video.frame_index[j : j + 1])[0][0]
    return {
        "title": f"{video_name} frame {video.frame_index[j]}",
        "image": video.images[j],
        "depth": scale * predictions["depth"][j],
        "true_depth": true_depth,
        "mask": video.mask,
        "registered": registered,
        "surface": surface,
    }


rows = [
    qualitative_row(p, v, pred, sparse, fold.per_frame)
    for p, v, pred, sparse, fold in zip(
        params.folds, params.videos, inputs.predictions, inputs.sparse, folds, strict=True
    )
]
qualitative_figure(rows, Path(snakemake.output.qualitative))
ct_residual_boxplot(folds, Path(snakemake.output.residuals))
training_curves_figure(folds, Path(snakemake.output.curves))
tables = training_data_tables(
    [Path(p) for p in inputs.calibrations],
    [Path(p) for p in inputs.sfm_quality],
    [Path(p) for p in inputs.sparse_stats],
)
text = "\n\n".join(
    [
        "# Results",
        "Made by the `report` rule from the files named in each heading.",
        "## Evaluation (results/fold_*/eval.csv)",
        metrics_tables(folds),
        "## Training data",
        tables,
        "## Figures",
        "![CT residuals](ct_residuals.png)\n\n![qualitative](qualitative.png)\n\n"
        "![training curves](training_curves.png)",
    ]
)
Path(snakemake.output.markdown).write_text(text + "\n")
logging.info("report written for folds %s", ", ".join(params.folds))
