"""End-to-end: the six training-data rules on a tiny rendered config, with the real pycolmap.

Checks the outputs, that a new sheet row runs only its own chain, that a parameter change
reruns its stage and what follows only, and that bad videos stop only their own jobs with a
message naming the file and the cause (``--keep-going`` finishes the rest).
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, snakemake

from endodepth.training_data.sparse_video import load_sparse_video
from endodepth.video import write_video

STAGES = ["undistort", "sfm", "filter_points", "smooth_visibility", "sparse_data"]
SHEET_HEADER = "video\tpatient\tcamera\tcalibration_video\tvideo_file\n"

pytestmark = pytest.mark.slow


def write_sheet(workdir: Path, rows: list[str]) -> None:
    (workdir / "config/videos.tsv").write_text(SHEET_HEADER + "".join(r + "\n" for r in rows))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("workflow")
    (root / "data").mkdir()
    (root / "config").mkdir()
    write_video(root / "data/v1.mp4", render_terrain(24, seed=7).frames, 10)
    write_video(root / "data/v2.mp4", render_terrain(24, seed=8).frames, 10)
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, (8, 200, 240, 3), dtype=np.uint8)
    write_video(root / "data/noise.mp4", noise, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    write_video(root / "data/blank.mp4", np.full((12, 200, 240, 3), 120, np.uint8), 10)
    (root / "data/empty.mp4").write_bytes(b"")
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {"videos": "config/videos.tsv", "folds": {"test": ["p1"], "validation": ["p1"]}}
    config["calibration"]["min_views"] = 6
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    write_sheet(root, ["v1\tp1\tcam1\tdata/calib.mp4\tdata/v1.mp4"])
    result = snakemake(
        root, "results/videos/v1/sparse_stats.tsv", "results/videos/v1/sfm_figure.png"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return root


def test_outputs_logs_and_benchmarks(workdir):
    video = workdir / "results/videos/v1"
    assert (workdir / "results/cameras/cam1/calibration.json").is_file()
    quality = pd.read_csv(video / "sfm_quality.tsv", sep="\t")
    assert quality.loc[quality["chosen"], "registered_fraction"].item() >= 0.95
    points = pd.read_parquet(video / "points.parquet")
    assert {"inlier_statistical", "inlier_triangulation_angle", "inlier"} <= set(points.columns)
    visibility = pd.read_parquet(video / "visibility.parquet")
    assert set(visibility["point"]) <= set(points.loc[points["inlier"], "point"])
    sparse = load_sparse_video(video / "sparse")
    assert (sparse.height, sparse.width) == (96, 128) and len(sparse) == 24
    stats = pd.read_csv(video / "sparse_stats.tsv", sep="\t")
    assert stats["projected_points_per_image_mean"].item() > 100
    assert (video / "sfm_figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for stage in ["calibrate", *STAGES, "sfm_figure"]:
        name = "cam1" if stage == "calibrate" else "v1"
        assert (workdir / f"logs/{stage}/{name}.log").is_file()
        assert (workdir / f"benchmarks/{stage}/{name}.tsv").is_file()


def test_parameter_change_reruns_its_stage_and_what_follows(workdir):
    config_path = workdir / "config/config.yaml"
    original = config_path.read_text()
    config = yaml.safe_load(original)
    config["visibility"]["range"] = 10
    config_path.write_text(yaml.safe_dump(config))
    try:
        result = snakemake(workdir, "-n", "results/videos/v1/sparse_stats.tsv")
    finally:
        config_path.write_text(original)
    assert result.returncode == 0, result.stderr[-3000:]
    planned = result.stdout + result.stderr
    assert "rule smooth_visibility:" in planned and "rule sparse_data:" in planned
    for stage in ["calibrate", "undistort", "sfm", "filter_points"]:
        assert f"rule {stage}:" not in planned


def test_new_row_runs_only_its_chain_and_bad_videos_fail_alone(workdir):
    write_sheet(
        workdir,
        [
            "v1\tp1\tcam1\tdata/calib.mp4\tdata/v1.mp4",
            "v2\tp1\tcam1\tdata/calib.mp4\tdata/v2.mp4",
            "noise\tp1\tcam1\tdata/calib.mp4\tdata/noise.mp4",
            "empty\tp1\tcam1\tdata/calib.mp4\tdata/empty.mp4",
            "noboard\tp1\tcam2\tdata/blank.mp4\tdata/v2.mp4",
        ],
    )
    v1_outputs = sorted((workdir / "results/videos/v1").rglob("*"))
    stamps = {p: p.stat().st_mtime_ns for p in v1_outputs}
    targets = [f"results/videos/{v}/sparse_stats.tsv" for v in ["v1", "v2"]]
    planned = snakemake(workdir, "-n", *targets)
    assert planned.returncode == 0, planned.stderr[-3000:]
    assert "rule calibrate:" not in planned.stdout
    assert planned.stdout.count("wildcards: video=v2") == len(STAGES)
    assert "video=v1" not in planned.stdout
    bad = [f"results/videos/{v}/sparse_stats.tsv" for v in ["noise", "empty", "noboard"]]
    result = snakemake(workdir, "--keep-going", *targets, *bad)
    assert result.returncode != 0
    assert (workdir / "results/videos/v2/sparse_stats.tsv").is_file()
    for video in ["noise", "empty", "noboard"]:
        assert not (workdir / f"results/videos/{video}/sparse_stats.tsv").exists()
    sfm_log = (workdir / "logs/sfm/noise.log").read_text()
    assert "results/videos/noise/undistorted: SfM registered" in sfm_log
    assert "data/empty.mp4" in (workdir / "logs/undistort/empty.log").read_text()
    calibration_log = (workdir / "logs/calibrate/cam2.log").read_text()
    assert "data/blank.mp4: the 9x6 checkerboard was found in 0 of 12 frames" in calibration_log
    assert {p: p.stat().st_mtime_ns for p in v1_outputs} == stamps
