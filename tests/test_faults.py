"""Fault injection: every bad input and failure named, nothing half-written (issue 13).

Each case asserts that the message names the file (or config key) and the cause, that the
failing job leaves no output as if complete, and, in the workflow runs, that other videos'
outputs are untouched. Unit-level cases call the stage's library functions on tiny generated
files; the workflow cases (marked ``slow``) run the real Snakemake on a tiny config. A full disk
is simulated with ``RLIMIT_FSIZE`` (a write past the limit fails with EFBIG; Python ignores
SIGXFSZ), so it needs no root.
"""

from __future__ import annotations

import contextlib
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import trimesh
import yaml
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, snakemake

from endodepth.camera import Camera
from endodepth.evaluation.ct import check_ct_units, read_landmarks, read_surface
from endodepth.learning.device import resolve_device
from endodepth.learning.model import ModelOptions
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
from endodepth.synthetic.surface_scene import make_video, surface_mesh
from endodepth.training_data.calibration import CalibrationOptions, calibrate_camera
from endodepth.training_data.sparse_video import save_sparse_video
from endodepth.training_data.undistortion import write_undistorted
from endodepth.video import read_frames, write_image, write_video

LANDMARKS_HEADER = "frame,landmark,u,v,x_mm,y_mm,z_mm\n"


@contextlib.contextmanager
def file_size_limit(limit_bytes: int):
    """A full disk for this process: writes past ``limit_bytes`` in one file fail."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def limit_file_size(limit_bytes: int):
    """``preexec_fn`` for a subprocess with a full disk."""
    return lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))


def noise_frames(count: int, height: int = 60, width: int = 80) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 255, (count, height, width, 3), dtype=np.uint8)


# ---- videos ----------------------------------------------------------------------------------


def test_zero_byte_video(tmp_path):
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.mp4.*(cannot be opened|no readable frame)"):
        read_frames(tmp_path / "empty.mp4")


def test_truncated_video(tmp_path):
    write_video(tmp_path / "full.mp4", noise_frames(10), 10)
    data = (tmp_path / "full.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut\.mp4.*(cannot be opened|no readable frame)"):
        read_frames(tmp_path / "cut.mp4")


def test_fake_video(tmp_path):
    (tmp_path / "fake.mp4").write_text("this is not a video\n" * 100)
    with pytest.raises(ValueError, match=r"fake\.mp4 cannot be opened by OpenCV"):
        read_frames(tmp_path / "fake.mp4")


def test_missing_video(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"gone\.mp4 does not exist"):
        read_frames(tmp_path / "gone.mp4")


def test_video_write_on_full_disk(tmp_path):
    with file_size_limit(20_000), pytest.raises(OSError, match=r"big\.mp4 failed: 0 of 10"):
        write_video(tmp_path / "big.mp4", noise_frames(10, 120, 160), 10)


def test_image_write_failure_names_the_file(tmp_path):
    with pytest.raises(OSError, match=r"nowhere/a\.png failed"):
        write_image(tmp_path / "nowhere" / "a.png", noise_frames(1)[0])
    with file_size_limit(2_000), pytest.raises(OSError, match=r"b\.png failed.*disk full"):
        write_image(tmp_path / "b.png", noise_frames(1)[0])


def test_calibration_video_without_board():
    blank = np.full((6, 120, 160, 3), 120, np.uint8)
    options = CalibrationOptions.from_config({"min_views": 3})
    with pytest.raises(Exception, match=r"blank\.mp4: the 9x6 checkerboard was found in 0 of 6"):
        calibrate_camera(blank, options, source="data/blank.mp4")


# ---- undistort ---------------------------------------------------------------------------------

CAMERA = Camera.from_dict(
    {
        "width": 80,
        "height": 60,
        "K": {"fx": 70.0, "fy": 70.0, "cx": 40.0, "cy": 30.0},
        "distortion": [-0.2, 0.05, 0.0, 0.0, 0.0],
    }
)


def undistort(folder: Path, frames: np.ndarray) -> int:
    return write_undistorted(folder, enumerate(frames), CAMERA, np.ones((60, 80), bool), 2)


def test_undistort_on_full_disk_leaves_no_folder(tmp_path):
    out = tmp_path / "v1" / "undistorted"
    with file_size_limit(8_000), pytest.raises(OSError, match=r"images/000000\.png failed"):
        undistort(out, noise_frames(24))
    assert not out.exists()
    assert list((tmp_path / "v1").iterdir()) == []  # no temporary folder either
    assert undistort(out, noise_frames(24)) == 24  # the rerun starts clean
    assert len(list((out / "images").glob("*.png"))) == 24


def test_undistort_disk_full_in_the_middle(tmp_path):
    """Frames fit, the camera file does not: still nothing at the output."""
    out = tmp_path / "undistorted"
    frames = np.zeros((5, 60, 80, 3), np.uint8)  # tiny PNGs, then a larger camera.json
    with file_size_limit(300), pytest.raises(OSError, match=r"camera\.json failed: File too"):
        write_undistorted(out, enumerate(frames), CAMERA, np.ones((60, 80), bool), 0)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_undistort_frame_of_another_size(tmp_path):
    out = tmp_path / "undistorted"
    with pytest.raises(
        ValueError, match=r"frame 0 is 40x30 but the camera was calibrated at 80x60"
    ):
        undistort(out, noise_frames(3, 30, 40))
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_undistort_never_overwrites(tmp_path):
    out = tmp_path / "undistorted"
    out.mkdir()
    with pytest.raises(FileExistsError, match=r"undistorted exists already"):
        undistort(out, noise_frames(2))


# ---- CT evaluation inputs ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def ct_files(tmp_path_factory):
    """A 60 mm box surface (mm) and 4 landmarks on it."""
    root = tmp_path_factory.mktemp("ct")
    box = trimesh.creation.box(extents=(60.0, 40.0, 30.0))
    box.export(root / "surface_mm.ply")
    trimesh.Trimesh(box.vertices * 1000, box.faces).export(root / "surface_x1000.ply")
    trimesh.Trimesh(box.vertices / 1000, box.faces).export(root / "surface_m.ply")
    rows = ["3,0,10,10,30,0,0", "3,1,20,10,0,20,0", "3,2,10,20,0,0,15", "3,3,20,20,-30,5,5"]
    (root / "landmarks.csv").write_text(LANDMARKS_HEADER + "\n".join(rows) + "\n")
    return root


def landmark_points(path: Path) -> np.ndarray:
    return read_landmarks(path)[["x_mm", "y_mm", "z_mm"]].to_numpy()


def test_ct_units_in_mm_pass(ct_files):
    surface = read_surface(ct_files / "surface_mm.ply")
    points = landmark_points(ct_files / "landmarks.csv")
    check_ct_units(surface, points, "surface_mm.ply", "landmarks.csv", 5.0)


@pytest.mark.parametrize("mesh", ["surface_x1000.ply", "surface_m.ply"])
def test_ct_mesh_in_wrong_units(ct_files, mesh):
    surface = read_surface(ct_files / mesh)
    points = landmark_points(ct_files / "landmarks.csv")
    with pytest.raises(ValueError, match=rf"{mesh}: the CT surface .* must be in millimetres"):
        check_ct_units(surface, points, mesh, "landmarks.csv", 5.0)


def test_landmarks_off_the_surface(ct_files):
    surface = read_surface(ct_files / "surface_mm.ply")
    points = landmark_points(ct_files / "landmarks.csv").copy()
    points[2] += [0.0, 0.0, 20.0]
    with pytest.raises(ValueError, match=r"landmarks\.csv: landmark row 3 lies 20 mm from"):
        check_ct_units(surface, points, "surface_mm.ply", "landmarks.csv", 5.0)


@pytest.mark.parametrize(
    ("row", "column", "cause"),
    [
        ("13,4,abc,,1.0", "u", "not a finite number"),  # the row
        ("13,4,1.5,2,1.0,2.0,", "z_mm", "not a finite number"),
        ("-1,4,1,2,1,2,3", "frame", "not an integer >= 0"),
        ("13,2.5,1,2,1,2,3", "landmark", "not an integer >= 0"),
        ("13,4,1,2,inf,2,3", "x_mm", "not a finite number"),
    ],
)
def test_malformed_landmark_row(tmp_path, row, column, cause):
    good = ["13,1,1,2,1,2,3", "13,2,1,2,1,2,3", "13,3,1,2,1,2,3"]
    path = tmp_path / "landmarks.csv"
    path.write_text(LANDMARKS_HEADER + "\n".join(good + [row]) + "\n")
    pattern = rf"landmarks\.csv: line 5 \(data row 4\), column {column}: .* is {cause}"
    with pytest.raises(ValueError, match=pattern):
        read_landmarks(path)


def test_landmarks_missing_column(tmp_path):
    path = tmp_path / "landmarks.csv"
    path.write_text("frame,landmark,u,v,x_mm,y_mm\n1,0,1,2,3,4\n")
    with pytest.raises(ValueError, match=r"landmarks\.csv: .* lacks the column\(s\) \['z_mm'\]"):
        read_landmarks(path)


def test_landmarks_empty_and_too_few(tmp_path):
    path = tmp_path / "landmarks.csv"
    path.write_text(LANDMARKS_HEADER)
    with pytest.raises(ValueError, match=r"landmarks\.csv: the landmarks CSV has no rows"):
        read_landmarks(path)
    path.write_text(LANDMARKS_HEADER + "7,0,1,2,3,4,5\n7,1,1,2,3,4,6\n")
    with pytest.raises(ValueError, match=r"frames \[7\] have fewer than 3 landmarks"):
        read_landmarks(path)


# ---- training options ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"frame_interval": [30, 5]}, r"frame_interval is \[30, 5\].*min must not exceed max"),
        ({"lr_min": 1e-2, "lr_max": 1e-3}, r"lr_min \(0\.01\) exceeds lr_max \(0\.001\)"),
        ({"device": "tpu9"}, r"training\.device is 'tpu9': use auto, cpu, cuda"),
        ({"epochz": 3}, r"section training: unknown key\(s\) \['epochz'\]"),
    ],
)
def test_training_options_rejected(section, message):
    with pytest.raises(ValueError, match=message):
        TrainingOptions.from_config(section)


def test_unknown_device_in_prediction():
    with pytest.raises(ValueError, match=r"'tpu9'"):
        resolve_device("tpu9")
    assert resolve_device("cpu").type == "cpu"


# ---- training: kill and resume, determinism, model.pt only at the end ---------------------------

MODEL = ModelOptions(
    first_channels=8, growth=4, down_layers=(2, 2), bottleneck_layers=1, up_layers=(2, 2)
)
TRAINING = {
    "epochs": 3,
    "pairs_per_epoch": 24,
    "validation_pairs": 4,
    "batch_size": 4,
    "frame_interval": [2, 6],
    "lambda_2_switch_epoch": 1,
    "lr_half_cycle_steps": 4,
    "device": "cpu",
    "autocast": "off",
    "num_workers": 0,
    "seed": 3,
}
TRAIN_SCRIPT = """
import sys, torch, yaml
from endodepth.learning.model import ModelOptions
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
torch.set_num_threads(1)
options, model, folders, out = yaml.safe_load(sys.argv[1])
train(TrainingOptions.from_config(options), ModelOptions.from_config(model), folders[:2],
      folders[2:], TrainingOutputs.in_folder(out))
"""


@pytest.fixture
def one_thread():
    """Tiny models: one thread is faster, and immune to a busy second core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def sparse_folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("sparse")
    scene = surface_mesh()
    for i, name in enumerate(["a", "b", "val"]):
        video, _ = make_video(n_frames=12, height=32, width=40, n_points=600, seed=i, scene=scene)
        save_sparse_video(root / name, video)
    return [str(root / name) for name in ["a", "b", "val"]]


def train_in_process(folders, out: Path) -> None:
    train(TrainingOptions.from_config(TRAINING), MODEL, folders[:2], folders[2:],
          TrainingOutputs.in_folder(out))  # fmt: skip


def start_training(folders, out: Path) -> subprocess.Popen:
    model = MODEL.to_dict()
    argument = yaml.safe_dump([TRAINING, model, folders, str(out)])
    return subprocess.Popen([sys.executable, "-c", TRAIN_SCRIPT, argument])


def test_training_is_deterministic(sparse_folders, tmp_path, one_thread):
    train_in_process(sparse_folders, tmp_path / "one")
    train_in_process(sparse_folders, tmp_path / "two")
    model = (tmp_path / "one" / "model.pt").read_bytes()
    assert (tmp_path / "two" / "model.pt").read_bytes() == model
    columns = ["epoch", "train_loss", "val_loss", "val_sfl", "val_dcl", "lr"]
    one, two = (pd.read_csv(tmp_path / run / "training_curves.csv") for run in ["one", "two"])
    pd.testing.assert_frame_equal(one[columns], two[columns])
    assert len(one) == TRAINING["epochs"]


@pytest.mark.slow
def test_killed_training_leaves_no_model_and_resumes_byte_identical(
    sparse_folders, tmp_path, one_thread
):
    killed = tmp_path / "killed"
    process = start_training(sparse_folders, killed)
    try:
        deadline = time.monotonic() + 300
        while not (killed / "checkpoints" / "last.pt").is_file():
            assert process.poll() is None, "training ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.kill()
    finally:
        process.wait()
    assert process.returncode != 0
    # while training ran (and after the kill), no declared output existed
    for name in ["model.pt", "training_curves.csv", "training_curves.png"]:
        assert not (killed / name).exists(), name
    assert (killed / "checkpoints" / "best.pt").is_file()
    train_in_process(sparse_folders, killed)  # the rerun resumes
    train_in_process(sparse_folders, tmp_path / "full")
    model = (tmp_path / "full" / "model.pt").read_bytes()
    assert (killed / "model.pt").read_bytes() == model
    columns = ["epoch", "train_loss", "val_loss", "lr"]
    resumed = pd.read_csv(killed / "training_curves.csv")[columns]
    pd.testing.assert_frame_equal(
        resumed, pd.read_csv(tmp_path / "full/training_curves.csv")[columns]
    )


# ---- the workflow: config and sheet checks at start, cross-video failures ---------------------


def tiny_workflow_config() -> dict:
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {"videos": "config/videos.tsv", "folds": {"test": ["p1"], "validation": ["p2"]}}
    config["calibration"]["min_views"] = 6
    return config


SHEET_COLUMNS = ["video", "patient", "camera", "calibration_video", "video_file"]


def write_sheet(path: Path, rows: list[list[str]], extra: list[str] = ()) -> None:
    lines = ["\t".join(SHEET_COLUMNS + list(extra))] + ["\t".join(row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


GOOD_ROWS = [
    ["v1", "p1", "cam1", "data/calib.mp4", "data/v1.mp4"],
    ["v2", "p2", "cam1", "data/calib.mp4", "data/v2.mp4"],
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("faults")
    for folder in ["data", "config"]:
        (root / folder).mkdir()
    write_video(root / "data/v1.mp4", render_terrain(16, seed=7).frames, 10)
    write_video(root / "data/v2.mp4", render_terrain(16, seed=8).frames, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    write_video(root / "data/blank.mp4", np.full((8, 200, 240, 3), 120, np.uint8), 10)
    (root / "data/empty.mp4").write_bytes(b"")
    (root / "data/fake.mp4").write_text("not a video\n" * 50)
    data = (root / "data/v2.mp4").read_bytes()
    (root / "data/cut.mp4").write_bytes(data[: len(data) // 3])
    (root / "config/config.yaml").write_text(yaml.safe_dump(tiny_workflow_config()))
    write_sheet(root / "config/videos.tsv", GOOD_ROWS)
    return root


def dry_run_with(workdir: Path, name: str, config: dict) -> subprocess.CompletedProcess:
    path = workdir / "config" / f"{name}.yaml"
    path.write_text(yaml.safe_dump(config))
    return snakemake(workdir, "-n", "results/videos/v1/undistorted", "--configfile", str(path))


def failed_with(result: subprocess.CompletedProcess, *patterns: str) -> None:
    assert result.returncode != 0
    text = result.stdout + result.stderr
    for pattern in patterns:
        assert re.search(pattern, text), f"{pattern!r} not in:\n{text[-3000:]}"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("change", "patterns"),
    [
        (
            {"folds": {"test": ["p1"], "validation": ["p1"]}},
            [r"patients \['p1'\] are both test patients and validation subjects"],
        ),
        ({"training": {"frame_interval": [30, 5]}}, [r"frame_interval is \[30, 5\]"]),
        ({"training": {"lr_min": 0.01, "lr_max": 0.001}}, [r"lr_min \(0\.01\) exceeds lr_max"]),
        ({"training": {"device": "tpu9"}}, [r"training\.device is 'tpu9'"]),
        ({"training": {"epochs": "ten"}}, [r"epochs", r"'ten' is not of type 'integer'"]),
        ({"undistort": {"frame_stepp": 2}}, [r"frame_stepp"]),
    ],
)
def test_config_error_stops_the_run_at_start(workdir, change, patterns):
    config = tiny_workflow_config()
    for section, values in change.items():
        config[section] = values if section == "folds" else config[section] | values
    before = snapshot(workdir / "results")
    failed_with(dry_run_with(workdir, "bad", config), *patterns)
    assert snapshot(workdir / "results") == before


SHEET_CASES = {
    "missing_video": (
        [["v1", "p1", "cam1", "data/calib.mp4", "data/nothere.mp4"], GOOD_ROWS[1]],
        [],
        [r"video v1: video_file file data/nothere\.mp4 does not exist"],
    ),
    "duplicate_id": ([GOOD_ROWS[0], GOOD_ROWS[0], GOOD_ROWS[1]], [], [r"repeated: \['v1'\]"]),
    "path_in_id": (
        [["../../x", "p1", "cam1", "data/calib.mp4", "data/v1.mp4"], GOOD_ROWS[1]],
        [],
        [r"is invalid", r"does not match"],
    ),
    "shell_in_file": (
        [["v1", "p1", "cam1", "data/calib.mp4", "data/v1.mp4; touch pwned"], GOOD_ROWS[1]],
        [],
        [r"data/v1\.mp4; touch pwned does not exist"],
    ),
    "two_calibrations": (
        [GOOD_ROWS[0], ["v2", "p2", "cam1", "data/blank.mp4", "data/v2.mp4"]],
        [],
        [r"cameras \['cam1'\] have several"],
    ),
    "ct_without_landmarks": (
        [GOOD_ROWS[0] + ["data/v1.mp4", ""], GOOD_ROWS[1] + ["", ""]],
        ["ct_surface", "landmarks"],
        [r"video v1 names a ct_surface file but no landmarks"],
    ),
    "removed_landmarks": (
        [GOOD_ROWS[0] + ["data/v1.mp4", "data/removed.csv"], GOOD_ROWS[1] + ["", ""]],
        ["ct_surface", "landmarks"],
        [r"video v1: landmarks file data/removed\.csv does not exist"],
    ),
    "unknown_test_patient": (
        [["v1", "p9", "cam1", "data/calib.mp4", "data/v1.mp4"], GOOD_ROWS[1]],
        [],
        [r"folds\.test: patients \['p1'\] are not in the video sheet"],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(SHEET_CASES))
def test_sheet_error_stops_the_run_at_start(workdir, case):
    rows, extra, patterns = SHEET_CASES[case]
    sheet = workdir / "config" / f"{case}.tsv"
    write_sheet(sheet, rows, extra)
    config = tiny_workflow_config() | {"videos": f"config/{case}.tsv"}
    before = snapshot(workdir / "results")
    failed_with(dry_run_with(workdir, case, config), str(sheet.name), *patterns)
    assert not (workdir / "pwned").exists() and snapshot(workdir / "results") == before


@pytest.mark.slow
def test_test_video_without_ct_is_said_loudly(workdir):
    result = snakemake(workdir, "-n", "results/videos/v1/undistorted")
    assert result.returncode == 0, result.stderr[-2000:]
    text = result.stdout + result.stderr
    assert "WARNING: test video v1 (fold_p1) has no ct_surface and landmarks" in text


@pytest.fixture(scope="module")
def built(workdir) -> Path:
    """v1 undistorted (the outputs other videos' failures must not touch)."""
    result = snakemake(workdir, "results/videos/v1/undistorted")
    assert result.returncode == 0, result.stderr[-3000:]
    return workdir


def snapshot(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


def bad_video_sheet(workdir: Path) -> None:
    rows = GOOD_ROWS + [
        ["empty", "p2", "cam1", "data/calib.mp4", "data/empty.mp4"],
        ["fake", "p2", "cam1", "data/calib.mp4", "data/fake.mp4"],
        ["cut", "p2", "cam1", "data/calib.mp4", "data/cut.mp4"],
        ["noboard", "p2", "cam2", "data/blank.mp4", "data/v2.mp4"],
    ]
    write_sheet(workdir / "config/videos.tsv", rows)


@pytest.mark.slow
def test_bad_videos_fail_alone_with_keep_going(built):
    bad_video_sheet(built)
    before = snapshot(built / "results/videos/v1")
    targets = [f"results/videos/{v}/undistorted" for v in ["v2", "empty", "fake", "cut", "noboard"]]
    result = snakemake(built, "--keep-going", *targets)
    assert result.returncode != 0
    assert len(list((built / "results/videos/v2/undistorted/images").glob("*.png"))) == 16
    for video in ["empty", "fake", "cut", "noboard"]:
        assert not (built / f"results/videos/{video}/undistorted").exists(), video
    assert not (built / "results/cameras/cam2/calibration.json").exists()
    logs = built / "logs"
    assert "data/empty.mp4" in (logs / "undistort/empty.log").read_text()
    assert "data/fake.mp4 cannot be opened" in (logs / "undistort/fake.log").read_text()
    assert "data/cut.mp4" in (logs / "undistort/cut.log").read_text()
    calibration = (logs / "calibrate/cam2.log").read_text()
    assert "data/blank.mp4: the 9x6 checkerboard was found in 0 of 8 frames" in calibration
    assert snapshot(built / "results/videos/v1") == before


@pytest.mark.slow
def test_failing_sfm_without_keep_going_stops_and_touches_nothing_else(built):
    """SfM of noise fails; without --keep-going the run stops, v1's outputs stay as they were."""
    rows = GOOD_ROWS + [["noise", "p2", "cam1", "data/calib.mp4", "data/noise.mp4"]]
    noise = np.random.default_rng(1).integers(0, 255, (8, 200, 240, 3), dtype=np.uint8)
    write_video(built / "data/noise.mp4", noise, 10)
    write_sheet(built / "config/videos.tsv", rows)
    before = snapshot(built / "results/videos/v1")
    result = snakemake(built, "results/videos/noise/sfm_quality.tsv")
    failed_with(result, r"rule sfm")
    assert (
        "results/videos/noise/undistorted: SfM registered"
        in (built / "logs/sfm/noise.log").read_text()
    )
    assert not (built / "results/videos/noise/sfm").exists()
    assert not (built / "results/videos/noise/sfm_quality.tsv").exists()
    assert (built / "results/videos/noise/undistorted/camera.json").is_file()
    assert snapshot(built / "results/videos/v1") == before


@pytest.mark.slow
def test_disk_full_fails_undistort_and_the_rerun_redoes_it(built):
    write_sheet(
        built / "config/videos.tsv",
        GOOD_ROWS + [["v3", "p2", "cam1", "data/calib.mp4", "data/v1.mp4"]],
    )
    before = snapshot(built / "results/videos/v1")
    result = snakemake(built, "results/videos/v3/undistorted", preexec_fn=limit_file_size(60_000))
    failed_with(result, r"rule undistort")
    log = (built / "logs/undistort/v3.log").read_text()
    assert re.search(r"writing the image .*/images/0000\d\d\.png failed \(disk full", log)
    assert not (built / "results/videos/v3/undistorted").exists()
    assert list((built / "results/videos/v3").glob(".undistorted*")) == []
    dry = snakemake(built, "-n", "results/videos/v3/undistorted")
    assert dry.returncode == 0 and "rule undistort:" in dry.stdout
    assert snapshot(built / "results/videos/v1") == before


@pytest.mark.slow
def test_list_changes_params_lists_only_changed_outputs(built):
    write_sheet(built / "config/videos.tsv", GOOD_ROWS)
    unchanged = snakemake(built, "--list-changes", "params", "results/videos/v1/undistorted")
    assert unchanged.returncode == 0, unchanged.stderr[-2000:]
    assert "results/" not in unchanged.stdout
    config = tiny_workflow_config()
    config["undistort"]["mask_erosion_px"] = 5
    path = built / "config/changed.yaml"
    path.write_text(yaml.safe_dump(config))
    changed = snakemake(built, "--configfile", str(path), "--list-changes", "params",
                        "results/videos/v1/undistorted")  # fmt: skip
    assert changed.returncode == 0, changed.stderr[-2000:]
    assert changed.stdout.split() == ["results/videos/v1/undistorted"]
