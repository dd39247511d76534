"""End-to-end: the six training-data rules on a tiny rendered config, with the real pycolmap.

Checks the outputs, that a video SfM splits in two goes on as two SfM segments, that a new
sheet row runs only its own chain, that a parameter change reruns its stage and what follows
only, and that bad input (videos, frame folders, intrinsics
files, masks, segments) stops only its own jobs with a message naming the file and the cause
(``--keep-going`` finishes the rest).
"""

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, snakemake

from endodepth.synthetic.dataset import SyntheticOptions, synthesize_subject
from endodepth.training_data.sparse_video import load_sparse_video
from endodepth.video import read_frames, write_video

STAGES = ["undistort", "sfm_features", "sfm_matches", "sfm", "filter_points"]
STAGES += ["smooth_visibility", "sparse_data"]
SHEET_HEADER = "video\tpatient\tcamera\tvideo_file\tstart\tend\n"
CAMERAS = [
    "camera\tcalibration\tboard_columns\tboard_rows\tsquare_mm\tintrinsics\tfov_mask",
    "cam1\tdata/calib.mp4\t9\t6\t2.0\t\t",
    "cam2\tdata/blank.mp4\t9\t6\t2.0\t\t",
    "negative\t\t\t\t\tdata/negative.yaml\t",
    "badmask\tdata/calib.mp4\t9\t6\t2.0\t\tdata/small_mask.png",
    "cavity\tdata/cavity/calibration.mp4\t9\t6\t2.0\t\t",
]

FIGURE_AND_STATS = ["sparse_stats.tsv", "sfm_figure.png"]

pytestmark = pytest.mark.slow


def write_sheet(workdir: Path, rows: list[str]) -> None:
    (workdir / "config/videos.tsv").write_text(SHEET_HEADER + "".join(r + "\n" for r in rows))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("workflow")
    (root / "data").mkdir()
    (root / "config").mkdir()
    v1, v2 = render_terrain(24, seed=7).frames, render_terrain(24, seed=8).frames
    write_video(root / "data/v1.mp4", v1, 10)
    write_video(root / "data/v2.mp4", v2, 10)
    write_video(root / "data/split.mp4", np.concatenate([v1[:12], v2[12:]]), 10)
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, (8, 200, 240, 3), dtype=np.uint8)
    write_video(root / "data/noise.mp4", noise, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    write_video(root / "data/blank.mp4", np.full((12, 200, 240, 3), 120, np.uint8), 10)
    (root / "data/empty.mp4").write_bytes(b"")
    (root / "data/no_images").mkdir()
    (root / "data/mixed").mkdir()
    for index, width in enumerate([240, 240, 200]):
        cv2.imwrite(str(root / f"data/mixed/{index:04d}.png"), np.zeros((200, width, 3), np.uint8))
    negative = {"width": 240, "height": 200, "fx": -150.0, "fy": 151.0, "cx": 121.3, "cy": 98.6}
    (root / "data/negative.yaml").write_text(yaml.safe_dump(negative | {"distortion": [0] * 5}))
    cv2.imwrite(str(root / "data/small_mask.png"), np.full((100, 120), 255, np.uint8))
    write_spliced_cavity(root / "data")
    (root / "config/cameras.tsv").write_text("\n".join(CAMERAS) + "\n")
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {"videos": "config/videos.tsv", "folds": {"test": ["p1"], "validation": ["p2"]}}
    config["calibration"]["min_views"] = 6
    config["sfm"]["first_octave"] = 0  # the rendered terrain, like the embedded cameras
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    rows = ["v1\tp1\tcam1\tdata/v1.mp4\t\t", "v2\tp2\tcam1\tdata/v2.mp4\t\t"]
    rows += ["split\tp1\tcam1\tdata/split.mp4\t\t", "spliced\tp3\tcavity\tdata/spliced.mp4\t\t"]
    write_sheet(root, rows)
    videos = ["v1", "split", "spliced"]
    targets = [f"results/videos/{v}/{f}" for v in videos for f in FIGURE_AND_STATS]
    result = snakemake(root, *targets)
    assert result.returncode == 0, result.stderr[-3000:]
    return root


def write_spliced_cavity(data: Path) -> None:
    """``spliced.mp4``: frames 8-39 of a small synthetic cavity video, then a tail spliced from
    before its start, shuffled (frames 3, 0, 6, 1, 5, 2, 7, 4); its camera's calibration video
    is ``cavity/calibration.mp4``."""
    options = SyntheticOptions(frames=48, width=240, height=216, calibration_frames=24)
    synthesize_subject("splice", options, data / "cavity")
    frames = read_frames(data / "cavity/video.mp4")
    write_video(data / "spliced.mp4", frames[[*range(8, 40), 3, 0, 6, 1, 5, 2, 7, 4]], 10)


def test_a_spliced_tail_leaves_the_training_data_and_the_rest_stays(workdir):
    """SfM registers the spliced tail (next to the frames it shows, far from frame 31); the
    jump check cuts it off, so the sparse data hold frames 0-31 and nothing of the tail."""
    video = workdir / "results/videos/spliced"
    quality = pd.read_csv(video / "sfm_quality.tsv", sep="\t", keep_default_na=False)
    chosen = quality[quality["chosen"]].iloc[0]
    assert chosen["model_registered"] == 40 and chosen["dropped_frames"] == 8
    assert "cut before 32: the camera jumps" in chosen["dropped"]
    sparse = load_sparse_video(video / "sparse")
    np.testing.assert_array_equal(sparse.frame_index, np.arange(32))
    points = pd.read_parquet(video / "points.parquet")
    visibility = pd.read_parquet(video / "visibility.parquet")
    assert visibility["frame"].max() == 31 and points["inlier"].sum() > 100
    assert "frames taken out" in (workdir / "logs/sfm/spliced.log").read_text()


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


def test_a_video_split_by_sfm_goes_on_as_two_segments(workdir):
    """Frames 0-11 and 12-23 show differently textured terrain: COLMAP matches no frame across
    and gives two models, each kept as an SfM segment (issue 10), not one of them dropped."""
    video = workdir / "results/videos/split"
    quality = pd.read_csv(video / "sfm_quality.tsv", sep="\t", keep_default_na=False)
    kept = quality[quality["segment"] >= 0]
    assert sorted(kept["segment"]) == [0, 1] and kept["registered"].sum() == 24
    assert (video / "sfm/segments/1/images.bin").is_file()
    sparse = load_sparse_video(video / "sparse")
    np.testing.assert_array_equal(sparse.frame_index, np.arange(24))
    assert len(set(sparse.segment[:12])) == len(set(sparse.segment[12:])) == 1
    assert sparse.segment[0] != sparse.segment[12]
    visibility = pd.read_parquet(video / "visibility.parquet")
    segment_of_frame = pd.Series(sparse.segment, index=sparse.frame_index)
    per_point = segment_of_frame.loc[visibility["frame"]].groupby(visibility["point"].values)
    assert (per_point.nunique() == 1).all()  # smoothing never spreads across segments
    points = pd.read_parquet(video / "points.parquet")
    assert sorted(points["segment"].unique()) == [0, 1]
    assert points.groupby("segment")["inlier"].sum().min() > 100
    stats = pd.read_csv(video / "sparse_stats.tsv", sep="\t")
    assert stats["segments"].item() == 2 and stats["registered_frames"].item() == 24
    log = (workdir / "logs/sfm/split.log").read_text()
    assert "fails the quality checks: registered 12/24 frames" in log
    assert "kept 2 SfM segment(s) with 24 of 24 frames" in log
    assert (video / "sfm_figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
            "v1\tp1\tcam1\tdata/v1.mp4\t\t",
            "v2\tp2\tcam1\tdata/v2.mp4\t\t",
            "noise\tp1\tcam1\tdata/noise.mp4\t\t",
            "empty\tp1\tcam1\tdata/empty.mp4\t\t",
            "noboard\tp1\tcam2\tdata/v2.mp4\t\t",
            "noimages\tp1\tcam1\tdata/no_images\t\t",
            "mixed\tp1\tcam1\tdata/mixed\t\t",
            "negative\tp1\tnegative\tdata/v2.mp4\t\t",
            "badmask\tp1\tbadmask\tdata/v2.mp4\t\t",
            "outside\tp1\tcam1\tdata/v2.mp4\t10\t30",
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
    bad_videos = ["noise", "empty", "noboard", "noimages", "mixed", "negative", "badmask"]
    bad_videos += ["outside"]
    bad = [f"results/videos/{v}/sparse_stats.tsv" for v in bad_videos]
    result = snakemake(workdir, "--keep-going", *targets, *bad)
    assert result.returncode != 0
    assert (workdir / "results/videos/v2/sparse_stats.tsv").is_file()
    for video in bad_videos:
        assert not (workdir / f"results/videos/{video}/sparse_stats.tsv").exists()
        assert not (workdir / f"results/videos/{video}/undistorted").exists() or video == "noise"
    undistort_logs = {v: workdir / f"logs/undistort/{v}.log" for v in bad_videos}
    assert "data/no_images holds no .png or .jpg image" in undistort_logs["noimages"].read_text()
    assert "0002.png is 200x200 but the frames before it are 240x200" in (
        undistort_logs["mixed"].read_text()
    )
    assert "data/small_mask.png is 120x100 but the camera's frames are 240x200" in (
        undistort_logs["badmask"].read_text()
    )
    assert "data/v2.mp4: segment [10, 30) lies outside its frames 0..23" in (
        undistort_logs["outside"].read_text()
    )
    negative_log = (workdir / "logs/calibrate/negative.log").read_text()
    assert "data/negative.yaml is not a valid intrinsics file: fx: -150.0" in negative_log
    sfm_log = (workdir / "logs/sfm/noise.log").read_text()
    assert "results/videos/noise/undistorted: SfM registered" in sfm_log
    assert "data/empty.mp4" in (workdir / "logs/undistort/empty.log").read_text()
    calibration_log = (workdir / "logs/calibrate/cam2.log").read_text()
    assert "data/blank.mp4: the 9x6 checkerboard was found in 0 of 12 frames" in calibration_log
    assert {p: p.stat().st_mtime_ns for p in v1_outputs} == stamps
