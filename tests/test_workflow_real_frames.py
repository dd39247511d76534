"""End-to-end on real footage: a folder of real in-vivo sinus frames (already undistorted,
1920x1080) with a known intrinsics file and the authors' field-of-view mask, a segment of it at
its camera's processing width (the camera sheet's column), through calibrate, undistort and SfM
to sparse data, with the real pycolmap (../shared/data/real_sinus_dev, see its SOURCE.txt);
and a second row of the folder, of a camera at the config's processing width, through
inference with no SfM."""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from workflow_runner import REPOSITORY, snakemake

from endodepth.grid import read_grid
from endodepth.learning.model import FCDenseNet, ModelOptions, save_model
from endodepth.training_data.sparse_video import load_sparse_video
from endodepth.video import read_frames

SHARED = Path(os.environ.get("ENDODEPTH_SHARED", REPOSITORY.parent / "shared"))
FRAMES = SHARED / "data" / "real_sinus_dev"
INTRINSICS = {"width": 1920, "height": 1080, "fx": 677.171, "fy": 677.171, "cx": 872.127}
INTRINSICS |= {"cy": 471.918, "distortion": [0, 0, 0, 0, 0]}  # camera_intrinsics_per_view
WIDTH, HEIGHT = 320, 180  # the processing resolution: 1920x1080 scaled by 1/6
CONFIG_WIDTH, CONFIG_HEIGHT = 160, 90  # the config's, for the camera without a width of its own
FIRST, END = 4584, 4604  # a 20-frame segment of the 35 (end exclusive)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not FRAMES.is_dir(), reason=f"real frames not found at {FRAMES}"),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("real_frames")
    (root / "config").mkdir()
    (root / "data").mkdir()
    (root / "data/sinus.yaml").write_text(yaml.safe_dump(INTRINSICS))
    mask = FRAMES / "undistorted_mask.bmp"
    (root / "config/cameras.tsv").write_text(
        "camera\tintrinsics\tfov_mask\tprocessing_width\tfirst_octave\n"
        f"sinus\tdata/sinus.yaml\t{mask}\t{WIDTH}\t-1\n"  # the camera's own width and octave
        f"sinus_config\tdata/sinus.yaml\t{mask}\t\t\n"  # the config's
    )
    (root / "config/videos.tsv").write_text(
        "video\tpatient\tcamera\tvideo_file\tstart\tend\trole\n"
        f"real\tr1\tsinus\t{FRAMES}\t{FIRST}\t{END}\tinference\n"
        f"other\tr2\tsinus_config\t{FRAMES}\t{FIRST}\t{END}\tinference\n"
    )
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config["folds"] = {"test": [], "validation": []}  # no training: data and inference only
    config["undistort"]["processing_width"] = CONFIG_WIDTH  # cameras without their own
    config["sfm"]["first_octave"] = 0  # the camera sheet gives the real camera its own, -1
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    result = snakemake(root, "results/videos/real/sparse_stats.tsv")
    assert result.returncode == 0, result.stderr[-3000:]
    return root


def test_known_intrinsics_become_the_calibration_without_a_board(workdir):
    calibration = json.loads((workdir / "results/cameras/sinus/calibration.json").read_text())
    assert calibration["K"] == {k: INTRINSICS[k] for k in ["fx", "fy", "cx", "cy"]}
    assert calibration["rms_px"] is None and calibration["views_used"] is None
    planned = snakemake(workdir, "-n", "results/videos/real/sparse_stats.tsv")
    assert "Nothing to be done" in planned.stdout + planned.stderr  # calibrate is not rerun


def test_without_folds_the_default_target_is_every_videos_training_data(workdir):
    planned = snakemake(workdir, "-n")
    assert planned.returncode == 0, planned.stderr[-3000:]
    for name in ["sparse_stats.tsv", "sfm_figure.png"]:  # of the row not built yet
        assert f"results/videos/other/{name}" in planned.stdout
    assert "rule train:" not in planned.stdout and "rule report:" not in planned.stdout


def test_frames_are_the_resized_segment_unchanged_with_the_given_mask(workdir):
    undistorted = workdir / "results/videos/real/undistorted"
    names = sorted(p.name for p in (undistorted / "images").glob("*.png"))
    assert names == [f"{index:06d}.png" for index in range(FIRST, END)]
    s = WIDTH / 1920
    camera = json.loads((undistorted / "camera.json").read_text())
    assert (camera["width"], camera["height"]) == (WIDTH, HEIGHT)
    expected = [677.171 * s, 677.171 * s, (872.127 + 0.5) * s - 0.5, (471.918 + 0.5) * s - 0.5]
    np.testing.assert_allclose([camera["K"][k] for k in ["fx", "fy", "cx", "cy"]], expected)
    source = cv2.imread(str(FRAMES / "00004590.jpg"))
    resized = cv2.resize(source, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    written = cv2.imread(str(undistorted / "images/004590.png"))
    np.testing.assert_array_equal(written, resized)  # no remap: distortion is all zero
    given = cv2.imread(str(FRAMES / "undistorted_mask.bmp"), cv2.IMREAD_GRAYSCALE) > 127
    given = cv2.resize(given.astype(np.float32), (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    mask = cv2.imread(str(undistorted / "fov_mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    inside = given > 0.5
    assert mask.sum() > 0.9 * inside.sum() and not (mask & ~inside).any()  # eroded, never outside


def test_sfm_and_sparse_data_at_the_processing_resolution(workdir):
    video = workdir / "results/videos/real"
    quality = pd.read_csv(video / "sfm_quality.tsv", sep="\t")
    chosen = quality[quality["chosen"]].iloc[0]
    assert chosen["frames"] == END - FIRST and chosen["registered_fraction"] >= 0.5
    grid = read_grid(video / "sparse/grid.json")
    assert (grid.raw.width, grid.undistorted.width) == (1920, WIDTH)
    # a pixel of the recorded frame maps to the network grid through the resize
    raw_uv = np.array([[960.0, 540.0]])
    undistorted_uv = (raw_uv + 0.5) * (WIDTH / 1920) - 0.5
    np.testing.assert_allclose(grid.undistorted_from_raw(raw_uv), undistorted_uv, atol=1e-6)
    sparse = load_sparse_video(video / "sparse")
    assert len(sparse) == chosen["registered"]
    assert "first_octave -1," in (workdir / "logs/sfm_features/real.log").read_text()


def test_depth_of_the_real_frame_folder_without_sfm(workdir):
    """The application phase on the real frames: a model of the config's size (untrained; the
    format ``load_model`` reads) in ``results/tiny/``, then ``infer`` on the video ``other``,
    whose SfM never ran: depth, 16-bit PNG and preview for each frame of the segment."""
    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    options = ModelOptions.from_config(config["model"])
    torch.manual_seed(0)
    save_model(FCDenseNet(options), workdir / "results/tiny/model.pt")
    target = "results/inference/tiny/other"
    result = snakemake(workdir, target)
    assert result.returncode == 0, result.stderr[-3000:]
    assert not (workdir / "results/videos/other/sfm").exists()
    out = workdir / target
    stems = [f"{index:06d}" for index in range(FIRST, END)]
    assert sorted(p.stem for p in (out / "depth").glob("*.npz")) == stems
    assert sorted(p.stem for p in (out / "depth_png").glob("*.png")) == stems
    with np.load(out / "depth" / f"{stems[0]}.npz") as data:
        depth = data["depth"]
    assert depth.shape == (CONFIG_HEIGHT, CONFIG_WIDTH)  # the config's processing width
    assert np.isfinite(depth).any() and (depth[np.isfinite(depth)] > 0).all()
    assert len(read_frames(out / "preview.mp4")) == END - FIRST  # OpenCV reads it back
