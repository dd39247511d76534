# Sheet loading, checks, wildcard constraints and input functions shared by all rules.

from pathlib import Path

import pandas as pd
from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from endodepth.folds import fold_videos

OPTIONAL_COLUMNS = ["ct_surface", "landmarks", "truth"]
FILE_COLUMNS = ["calibration_video", "video_file"] + OPTIONAL_COLUMNS


validate(config, schema="../schemas/config.schema.yaml")


def load_video_sheet(path):
    """Read and check the video sheet; every problem is reported with the sheet's path."""
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"video sheet {path} (config key `videos`) does not exist"
        )
    sheet = pd.read_csv(path, sep="\t", dtype=str, comment="#", keep_default_na=False)
    for column in OPTIONAL_COLUMNS:
        if column not in sheet:
            sheet[column] = ""
    try:
        validate(sheet.replace("", None), schema="../schemas/videos.schema.yaml")
    except WorkflowError as error:
        raise WorkflowError(f"video sheet {path} is invalid (rows count from 0)", error)
    duplicated = sheet["video"][sheet["video"].duplicated()].tolist()
    if duplicated:
        raise ValueError(f"{path}: video ids must be unique; repeated: {duplicated}")
    calibrations = sheet.groupby("camera")["calibration_video"].nunique()
    ambiguous = calibrations[calibrations > 1].index.tolist()
    if ambiguous:
        raise ValueError(
            f"{path}: each camera needs one calibration video; cameras {ambiguous} have several"
        )
    for row in sheet.itertuples():
        for column in FILE_COLUMNS:
            value = getattr(row, column)
            if value and not value.startswith("results/") and not Path(value).exists():
                raise FileNotFoundError(
                    f"{path}: video {row.video}: {column} file {value} does not exist; "
                    "fix the path in the sheet or remove the row"
                )
    return sheet.set_index("video", drop=False)


def check_folds(sheet, folds):
    patients = set(sheet["patient"])
    for role in ["test", "validation"]:
        unknown = sorted(set(folds[role]) - patients)
        if unknown:
            raise ValueError(
                f"config folds.{role}: patients {unknown} are not in the video sheet "
                f"{config['videos']} (known: {sorted(patients)})"
            )


videos = load_video_sheet(config["videos"])
check_folds(videos, config["folds"])


wildcard_constraints:
    video="|".join(videos.index),
    camera="|".join(videos["camera"].unique()),
    patient="|".join(videos["patient"].unique()),
    subject="[A-Za-z0-9_-]+",


def video_row(wildcards):
    return videos.loc[wildcards.video]


def camera_calibration_video(wildcards):
    return videos.loc[videos["camera"] == wildcards.camera, "calibration_video"].iloc[0]


def video_calibration(wildcards):
    return f"results/cameras/{video_row(wildcards)['camera']}/calibration.json"


def fold_of(patient):
    """Training, validation and test videos of the fold of test patient ``patient``."""
    return fold_videos(videos, patient, config["folds"]["validation"])


def sparse_folders(video_ids):
    return [f"results/videos/{video}/sparse" for video in video_ids]


def fold_training_sparse(wildcards):
    return sparse_folders(fold_of(wildcards.patient).training)


def fold_validation_sparse(wildcards):
    return sparse_folders(fold_of(wildcards.patient).validation)


def final_targets():
    evaluations = [f"results/fold_{p}/eval.csv" for p in config["folds"]["test"]]
    return evaluations + ["results/report/report.md"]


def has(video, column):
    return bool(videos.loc[video, column])


def fold_evaluations(wildcards):
    """Per-video evaluation tables of a fold: SfM always, dense truth and CT where available."""
    tables = []
    for video in fold_of(wildcards.patient).test:
        prefix = f"results/fold_{wildcards.patient}/eval/{video}"
        tables.append(f"{prefix}.sfm.parquet")
        if has(video, "truth"):
            tables.append(f"{prefix}.dense_truth.parquet")
        if has(video, "ct_surface") and has(video, "landmarks"):
            tables.append(f"{prefix}.ct.parquet")
    return tables


def sheet_file(column):
    """Input function: the sheet's file in ``column`` for the video of the wildcards."""

    def input_file(wildcards):
        return videos.loc[wildcards.video, column]

    return input_file


def optional_truth(wildcards):
    return (
        [videos.loc[wildcards.video, "truth"]] if has(wildcards.video, "truth") else []
    )


def qualitative_video(patient):
    """The fold's first test video: the one the report shows."""
    return fold_of(patient).test[0]


def report_inputs(wildcards):
    folds = config["folds"]["test"]
    inputs = {
        "summaries": [f"results/fold_{p}/eval.csv" for p in folds],
        "per_frame": [f"results/fold_{p}/eval_per_frame.parquet" for p in folds],
        "curves": [f"results/fold_{p}/training_curves.csv" for p in folds],
        "predictions": [
            f"results/fold_{p}/predictions/{qualitative_video(p)}.npz" for p in folds
        ],
        "sparse": [f"results/videos/{qualitative_video(p)}/sparse" for p in folds],
        "calibrations": [
            f"results/cameras/{camera}/calibration.json"
            for camera in videos["camera"].unique()
        ],
        "sfm_quality": [f"results/videos/{v}/sfm_quality.tsv" for v in videos.index],
        "sfm_figures": [f"results/videos/{v}/sfm_figure.png" for v in videos.index],
        "sparse_stats": [f"results/videos/{v}/sparse_stats.tsv" for v in videos.index],
    }
    for p in folds:
        video = qualitative_video(p)
        if has(video, "ct_surface") and has(video, "landmarks"):
            inputs[f"ct_clouds_{p}"] = f"results/fold_{p}/eval/{video}.ct_clouds.npz"
            inputs[f"ct_surface_{p}"] = videos.loc[video, "ct_surface"]
        if has(video, "truth"):
            inputs[f"truth_{p}"] = videos.loc[video, "truth"]
    return inputs
