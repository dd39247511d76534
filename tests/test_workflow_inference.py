"""End-to-end: the ``infer`` rule on a tiny config, with a model and a video that SfM never saw.

A ``model.pt`` saved from an untrained FCDenseNet of the tiny config's size (the format
``load_model`` reads) is put in ``results/tiny/``; the rule then needs only the calibration and
the undistorted frames of the video: no SfM, sparse data or training job is scheduled. Checks
every frame's files, the log's rates and that the preview video reads back in OpenCV.
"""

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, snakemake

from endodepth.learning.model import FCDenseNet, ModelOptions, save_model
from endodepth.video import read_frames, write_video

pytestmark = pytest.mark.slow

FRAMES = 12
TARGET = "results/inference/tiny/v1"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("inference")
    (root / "data").mkdir()
    (root / "config").mkdir()
    write_video(root / "data/v1.mp4", render_terrain(FRAMES, seed=7).frames, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {"videos": "config/videos.tsv", "folds": {"test": ["p1"], "validation": ["p2"]}}
    config["calibration"]["min_views"] = 6
    config["sfm"]["first_octave"] = 0  # the rendered terrain, like the embedded cameras
    config["sparse_data"] |= {"height": 64, "width": 96}
    config["model"] |= {"first_channels": 16, "down_layers": [1] * 5, "up_layers": [1] * 5}
    config["model"]["bottleneck_layers"] = 1
    config["inference"] |= {"point_clouds": True, "preview_height": 64}
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    cameras = "camera\tcalibration\tboard_columns\tboard_rows\tsquare_mm\tintrinsics\tfov_mask\n"
    (root / "config/cameras.tsv").write_text(cameras + "cam1\tdata/calib.mp4\t9\t6\t2.0\t\t\n")
    sheet = "video\tpatient\tcamera\tvideo_file\n"
    rows = "v1\tp1\tcam1\tdata/v1.mp4\nv2\tp2\tcam1\tdata/v1.mp4\n"
    (root / "config/videos.tsv").write_text(sheet + rows)
    torch.manual_seed(0)
    options = ModelOptions.from_config(config["model"])
    (root / "results/tiny").mkdir(parents=True)
    save_model(FCDenseNet(options), root / "results/tiny/model.pt")
    return root


def test_inference_needs_no_sfm_and_writes_every_frame(workdir):
    dry = snakemake(workdir, TARGET, "--dry-run")
    assert dry.returncode == 0, dry.stderr[-3000:]
    scheduled = dry.stdout.split("Job stats:")[-1].split("Reasons:")[0]
    assert "infer" in scheduled and "undistort" in scheduled
    for rule in ["sfm", "sparse_data", "train", "predict"]:
        assert f"\n{rule} " not in scheduled, scheduled
    result = snakemake(workdir, TARGET)
    assert result.returncode == 0, result.stderr[-3000:]
    out = workdir / TARGET
    undistorted = sorted((workdir / "results/videos/v1/undistorted/images").glob("*.png"))
    stems = [p.stem for p in undistorted]
    assert len(stems) == FRAMES
    assert sorted(p.stem for p in (out / "depth").glob("*.npz")) == stems
    assert sorted(p.stem for p in (out / "depth_png").glob("*.png")) == stems
    assert sorted(p.stem for p in (out / "points").glob("*.ply")) == stems
    image = cv2.imread(str(undistorted[0]))
    with np.load(out / "depth" / f"{stems[0]}.npz") as data:
        assert data["depth"].shape == image.shape[:2] and np.isfinite(data["depth"]).any()
    frames = pd.read_csv(out / "frames.tsv", sep="\t")
    assert len(frames) == FRAMES and (frames["depth_png_scale"] > 0).all()
    log = (workdir / "logs/infer/tiny/v1.log").read_text()
    assert "frames/s" in log and "network grid 96x64" in log
    assert (workdir / "benchmarks/infer/tiny/v1.tsv").is_file()
    assert len(read_frames(out / "preview.mp4")) == FRAMES  # OpenCV reads it back
