"""Fault injection: every bad input and failure named, nothing half-written (issue 13; the
real-footage cases of issue 31 and the guard against orphaned jobs, ``exclusive_job``).

Each case asserts that the message names the file (or config key) and the cause, that the
failing job leaves no output as if complete, and, in the workflow runs, that other videos'
outputs are untouched. Unit-level cases call the stage's library functions on tiny generated
files; the workflow cases (marked ``slow``) run the real Snakemake on a tiny config, all in one
working directory and one batch of runs (``workflow_runner.snakemake_runs``). A full disk
is simulated with ``RLIMIT_FSIZE`` (a write past the limit fails with EFBIG; Python ignores
SIGXFSZ), so it needs no root.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import resource
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
import trimesh
import yaml
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, Run, RunResult, snakemake_runs

from endodepth import atomic
from endodepth.atomic import atomic_path, exclusive_job
from endodepth.camera import Camera, read_intrinsics
from endodepth.evaluation.ct import check_ct_units, read_landmarks, read_surface
from endodepth.learning.device import resolve_device
from endodepth.learning.model import (
    FCDenseNet,
    ModelFileError,
    ModelOptions,
    load_model,
    model_state,
    save_model,
)
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
from endodepth.sheets import SheetError, read_sheet
from endodepth.synthetic.surface_scene import make_video, surface_mesh
from endodepth.training_data.calibration import (
    CalibrationError,
    CalibrationOptions,
    Checkerboard,
    calibrate_camera,
    known_calibration,
    load_calibration,
    save_calibration,
)
from endodepth.training_data.sfm import SfmOptions, extract_features
from endodepth.training_data.sparse_video import save_sparse_video
from endodepth.training_data.undistortion import (
    check_field_of_view,
    processing_camera,
    raw_fov_mask,
    read_fov_mask,
    read_mask,
    write_undistorted,
)
from endodepth.video import iter_frames, read_frames, read_image_file, write_image, write_video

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
    board = Checkerboard(inner_corners=(9, 6), square_mm=2.0)
    options = CalibrationOptions.from_config({"min_views": 3})
    pattern = (
        r"blank\.mp4: the 9x6 checkerboard was found in 0 of 6 .* board_columns and board_rows"
    )
    with pytest.raises(CalibrationError, match=pattern):
        calibrate_camera(blank, board, options, source="data/blank.mp4")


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


@contextlib.contextmanager
def one_thread():
    """Tiny models: one thread is faster, and immune to a busy second core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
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
    with one_thread():
        train(TrainingOptions.from_config(TRAINING), MODEL, folders[:2], folders[2:],
              TrainingOutputs.in_folder(out))  # fmt: skip


@pytest.fixture(scope="module")
def full_training(sparse_folders, tmp_path_factory) -> Path:
    """One uninterrupted training: the reference of the determinism and resume cases."""
    out = tmp_path_factory.mktemp("full")
    train_in_process(sparse_folders, out)
    return out


def start_training(folders, out: Path) -> subprocess.Popen:
    model = MODEL.to_dict()
    argument = yaml.safe_dump([TRAINING, model, folders, str(out)])
    return subprocess.Popen([sys.executable, "-c", TRAIN_SCRIPT, argument])


def test_training_is_deterministic(sparse_folders, full_training, tmp_path):
    train_in_process(sparse_folders, tmp_path / "two")
    model = (full_training / "model.pt").read_bytes()
    assert (tmp_path / "two" / "model.pt").read_bytes() == model
    columns = ["epoch", "train_loss", "val_loss", "val_sfl", "val_dcl", "lr"]
    one, two = (
        pd.read_csv(run / "training_curves.csv") for run in [full_training, tmp_path / "two"]
    )
    pd.testing.assert_frame_equal(one[columns], two[columns])
    assert len(one) == TRAINING["epochs"]


@pytest.mark.slow
def test_killed_training_leaves_no_model_and_resumes_byte_identical(
    sparse_folders, full_training, tmp_path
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
    model = (full_training / "model.pt").read_bytes()
    assert (killed / "model.pt").read_bytes() == model
    columns = ["epoch", "train_loss", "val_loss", "lr"]
    resumed = pd.read_csv(killed / "training_curves.csv")[columns]
    pd.testing.assert_frame_equal(
        resumed, pd.read_csv(full_training / "training_curves.csv")[columns]
    )


# ---- the real-footage path (issue 31): frames, intrinsics, masks, sheets, model files ----------
# (a damaged undistorted frame met by inference: tests/test_inference.py)

SHARED = Path(os.environ.get("ENDODEPTH_SHARED", REPOSITORY.parent / "shared"))
REAL_FRAMES = SHARED / "data" / "real_sinus_dev"
SCHEMAS = REPOSITORY / "workflow/schemas"


def jpeg_bytes() -> bytes:
    """A 160x120 JPEG of blurred noise."""
    image = cv2.GaussianBlur(noise_frames(1, 120, 160)[0], (0, 0), 3)
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    return data.tobytes()


def test_truncated_jpeg_frame_is_named(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    data = jpeg_bytes()
    (folder / "000001.jpg").write_bytes(data)
    (folder / "000002.jpg").write_bytes(data[: len(data) * 2 // 3])
    (folder / "000003.jpg").write_bytes(data)
    assert cv2.imread(str(folder / "000002.jpg")) is not None  # OpenCV alone fills it with grey
    frames = iter_frames(folder)
    assert next(frames)[0] == 1
    with pytest.raises(ValueError, match=r"frame .*/000002\.jpg is a truncated JPEG"):
        next(frames)


def test_damaged_png_frame_is_named(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    write_image(folder / "000001.png", noise_frames(1)[0])
    data = (folder / "000001.png").read_bytes()
    (folder / "000002.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"frame .*/000002\.png cannot be read as an image"):
        read_frames(folder)


def test_jpeg_with_bytes_after_its_end_marker_is_whole(tmp_path):
    data = jpeg_bytes()
    (tmp_path / "padded.jpg").write_bytes(data + b"\0" * 64)  # a maker's trailer or padding
    np.testing.assert_array_equal(
        read_image_file(tmp_path / "padded.jpg"),
        cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
    )


@pytest.mark.skipif(not REAL_FRAMES.is_dir(), reason=f"real frames not found at {REAL_FRAMES}")
def test_real_frames_pass_the_decode_check():
    assert [index for index, _ in iter_frames(REAL_FRAMES)] == list(range(4584, 4619))


@pytest.mark.parametrize(
    ("line", "key", "value"),
    [
        ("fx: .nan", "fx", "nan"),
        ("fy: .inf", "fy", "inf"),
        ("cy: .inf", "cy", "inf"),
        ("distortion: [.nan, 0, 0, 0, 0]", "distortion/0", "nan"),
        ("distortion: [0, 0, 0, -.inf]", "distortion/3", "-inf"),
    ],
)
def test_nan_or_inf_in_an_intrinsics_file_is_named(tmp_path, line, key, value):
    good = {"width": 240, "height": 200, "fx": 150.0, "fy": 150.0, "cx": 120.0, "cy": 100.0}
    good["distortion"] = [0.0] * 5
    lines = [f"{k}: {v}" for k, v in good.items() if k != key.split("/")[0]] + [line]
    path = tmp_path / "scope.yaml"
    path.write_text("\n".join(lines) + "\n")
    pattern = rf"scope\.yaml is not a valid intrinsics file: {key}: {value} is not a finite number"
    with pytest.raises(ValueError, match=pattern):
        read_intrinsics(path)


def test_nan_in_a_json_intrinsics_or_calibration_file_is_named(tmp_path):
    (tmp_path / "scope.json").write_text(
        '{"width": 240, "height": 200, "fx": NaN, "fy": 150, "cx": 120, "cy": 100, '
        '"distortion": [0, 0, 0, 0]}'
    )
    with pytest.raises(ValueError, match=r"scope\.json is not a valid intrinsics file: fx: nan"):
        read_intrinsics(tmp_path / "scope.json")
    calibration = known_calibration(replace(CAMERA, distortion=(np.nan, 0.0, 0.0, 0.0, 0.0)))
    save_calibration(tmp_path / "calibration.json", calibration)
    pattern = r"calibration\.json is not a valid calibration file .*: distortion/0: nan is not a"
    with pytest.raises(ValueError, match=pattern):
        load_calibration(tmp_path / "calibration.json")


def circle(shape=(60, 80), radius=22) -> np.ndarray:
    rows, columns = np.mgrid[: shape[0], : shape[1]]
    return np.hypot(rows - shape[0] / 2, columns - shape[1] / 2) <= radius


def test_one_mask_rule_for_255_1_and_jpeg_masks(tmp_path):
    inside = circle()
    assert cv2.imwrite(str(tmp_path / "mask255.png"), inside.astype(np.uint8) * 255)
    assert cv2.imwrite(str(tmp_path / "mask1.png"), inside.astype(np.uint8))  # 0/1, once 0 %
    assert cv2.imwrite(str(tmp_path / "mask.jpg"), inside.astype(np.uint8) * 255)
    np.testing.assert_array_equal(read_mask(tmp_path / "mask255.png"), inside)
    np.testing.assert_array_equal(read_mask(tmp_path / "mask1.png"), inside)
    assert (read_mask(tmp_path / "mask.jpg") != inside).mean() < 0.01  # JPEG's ringing is outside
    camera = Camera.pinhole(np.diag([70.0, 70.0, 1.0]), 80, 60)
    np.testing.assert_array_equal(read_fov_mask(tmp_path / "mask1.png", camera, camera), inside)


@pytest.mark.skipif(not REAL_FRAMES.is_dir(), reason=f"real frames not found at {REAL_FRAMES}")
def test_anti_aliased_real_mask_keeps_its_field_of_view():
    mask = REAL_FRAMES / "undistorted_mask.bmp"  # every gray value 0..255 on its edge
    np.testing.assert_array_equal(
        read_mask(mask), cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE) > 127
    )


@pytest.mark.parametrize(("radius", "percent"), [(0, "0.0"), (7, "3.1")])
def test_empty_or_near_empty_mask_is_named(tmp_path, radius, percent):
    image = (circle(radius=radius) if radius else np.zeros((60, 80), bool)).astype(np.uint8)
    assert cv2.imwrite(str(tmp_path / "mask.png"), image * 255)
    camera = Camera.pinhole(np.diag([70.0, 70.0, 1.0]), 80, 60)
    pattern = rf"mask\.png: the field of view covers {percent} % of the frame, less than 5 %"
    with pytest.raises(ValueError, match=pattern):
        read_fov_mask(tmp_path / "mask.png", camera, camera)


def test_field_of_view_of_a_dark_video_is_refused():
    frames = np.zeros((4, 60, 80, 3), np.uint8)
    frames[:, 20:26, 30:36] = 200  # a bright speck in a dark video
    with pytest.raises(ValueError, match=r"v1\.mp4: the field of view covers 0\.8 % of the"):
        check_field_of_view(raw_fov_mask(frames, 12), "data/v1.mp4", "lower mask_threshold")


def test_sheet_row_with_more_cells_than_the_header_is_named(tmp_path):
    path = tmp_path / "videos.tsv"
    path.write_text(
        "video\tpatient\tcamera\tvideo_file\n# a comment\n"
        "v1\tp1\tcam1\tdata/v1.mp4\nv2\tp2\tcam1\tdata/v2.mp4\t\n"  # a trailing tab
    )
    schema = yaml.safe_load((SCHEMAS / "videos.schema.yaml").read_text())
    pattern = r"videos\.tsv, row 2 \(video v2\): 5 cells but the header has 4 columns; remove"
    with pytest.raises(SheetError, match=pattern):
        read_sheet(path, schema, "videos")


def write_checkpoint(path: Path, change) -> None:
    """A model.pt whose contents are ``change(model_state(...))``."""
    torch.save(change(model_state(FCDenseNet(MODEL))), path)


def other_architecture(state: dict) -> dict:
    wider = ModelOptions(
        **(MODEL.to_dict() | {"growth": 6, "down_layers": (2, 2, 2)} | {"up_layers": (2, 2, 2)})
    )
    return state | {"state_dict": FCDenseNet(wider).state_dict()}


MODEL_FILES = {
    "empty": (lambda path: path.write_bytes(b""), r"is empty"),
    "text": (lambda path: path.write_text("not a model\n"), r"is not a PyTorch file"),
    "tensor": (lambda path: torch.save(torch.zeros(3), path), r"holds a Tensor, not a model"),
    "state_dict": (
        lambda path: torch.save(FCDenseNet(MODEL).state_dict(), path),
        r"holds a bare state dict without the architecture",
    ),
    "network": (
        lambda path: torch.save(FCDenseNet(MODEL), path),
        r"holds Python objects besides weights",
    ),
    "architecture": (
        lambda path: write_checkpoint(path, other_architecture),
        r"its weights do not fit the architecture it names \(\d+ keys unexpected \(e\.g\. "
        r"down_blocks\.2\..*; \d+ shapes differ \(e\.g\. .* in the file, .* expected\)\)",
    ),
    "version": (
        lambda path: write_checkpoint(
            path, lambda state: state | {"model": state["model"] | {"dropout": 0.2}}
        ),
        r"its architecture cannot be read .*unknown key\(s\) \['dropout'\].*another version",
    ),
}


@pytest.mark.parametrize("case", [*MODEL_FILES, "truncated"])
def test_bad_model_file_is_named_in_one_line(tmp_path, case):
    path = tmp_path / "model.pt"
    if case == "truncated":
        save_model(FCDenseNet(MODEL), path)
        path.write_bytes(path.read_bytes()[:-1000])
        pattern = r"is truncated"
    else:
        write, pattern = MODEL_FILES[case]
        write(path)
    with pytest.raises(ModelFileError) as error:
        load_model(path)
    message = str(error.value)
    assert re.search(rf"^{re.escape(str(path))}:? {pattern}", message), message
    assert "\n" not in message and message.endswith("(delete it to retrain)")


def test_sparse_data_on_full_disk_names_the_folder(tmp_path):
    video, _ = make_video(
        n_frames=8, height=64, width=80, n_points=40, seed=0, scene=surface_mesh()
    )
    out = tmp_path / "v1" / "sparse"
    pattern = r"writing .*/v1/sparse failed: \d+ requested and \d+ written \(disk full or not"
    with file_size_limit(60_000), pytest.raises(OSError, match=pattern):
        with atomic_path(out) as folder:
            save_sparse_video(folder, video)  # NumPy's short write names no file
    assert list((tmp_path / "v1").iterdir()) == []


@pytest.mark.parametrize("limit_bytes", [0, 20_000])
def test_sfm_features_on_full_disk_name_the_database(tmp_path, limit_bytes):
    """A full disk when the feature mask (0 bytes) or COLMAP's database (20 kB) is written."""
    frames = noise_frames(4, 120, 160)
    names = [f"{index:06d}.png" for index in range(len(frames))]
    for name, frame in zip(names, frames, strict=True):
        write_image(tmp_path / name, cv2.GaussianBlur(frame, (5, 5), 1.0))
    write_image(tmp_path / "mask.png", np.full((120, 160), 255, np.uint8))
    K = np.array([[120.0, 0.0, 80.0], [0.0, 120.0, 60.0], [0.0, 0.0, 1.0]])
    database = tmp_path / "v1" / "sfm_features.db"
    pattern = rf"{re.escape(str(database))}.*\(disk full or not writable\?\)$"
    options = SfmOptions(clahe_clip_limit=0.0)
    with file_size_limit(limit_bytes), pytest.raises(OSError, match=pattern):
        extract_features(tmp_path, names, tmp_path / "mask.png", K, database, options)
    assert list((tmp_path / "v1").iterdir()) == []


def test_segment_in_a_gap_of_the_numbering_is_named(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for index in [*range(5), *range(20, 25)]:
        write_image(folder / f"{index:06d}.png", noise_frames(1, 8, 8)[0])
    pattern = r"segment \[8, 15\) falls in a gap of its numbering \(no frame between 4 and 20\)"
    with pytest.raises(ValueError, match=pattern):
        list(iter_frames(folder, 8, 15))


def test_hidden_apple_double_files_are_skipped_with_a_log_line(tmp_path, caplog):
    folder = tmp_path / "frames"
    folder.mkdir()
    for index in [1, 2]:
        write_image(folder / f"{index:06d}.jpg", noise_frames(1, 8, 8)[0])
        (folder / f"._{index:06d}.jpg").write_bytes(b"\x00\x05\x16\x07" + bytes(4092))
    with caplog.at_level(logging.INFO, logger="endodepth.video"):
        assert [index for index, _ in iter_frames(folder)] == [1, 2]
    assert "2 hidden image file(s) skipped, e.g. ._000001.jpg" in caplog.text


def test_processing_width_above_the_recorded_width_is_refused():
    pattern = r"cam1/calibration\.json: processing_width 160 is above the recorded frames' width 80"
    with pytest.raises(ValueError, match=pattern):
        processing_camera(CAMERA, 160, "results/cameras/cam1/calibration.json")


def test_two_writers_of_one_output_are_not_blamed_on_the_disk(tmp_path):
    """Two runs with --nolock write the same temporary: the second finds it there, the first
    finds it gone (the second removed it when it failed)."""
    out = tmp_path / "undistorted"
    collision = r"another run may be writing the same output"
    with pytest.raises(OSError, match=rf"undistorted failed: No such file .*; {collision}"):
        with atomic_path(out) as first:
            first.mkdir()
            with pytest.raises(OSError, match=rf"undistorted failed: File exists: .*; {collision}"):
                with atomic_path(out) as second:
                    second.mkdir()
    assert list(tmp_path.iterdir()) == []


# ---- one job per output: exclusive_job against an orphaned job ---------------------------------

HOLD_SCRIPT = """
import fcntl, os, signal, socket, sys, time
from pathlib import Path
from endodepth.atomic import exclusive_job
output, mode = Path(sys.argv[1]), sys.argv[2]
if mode == "elsewhere":  # a job of another host on a shared file system, for a second
    output.parent.mkdir(parents=True)
    fd = os.open(output.with_name(output.name + ".lock"), os.O_RDWR | os.O_CREAT)
    fcntl.lockf(fd, fcntl.LOCK_EX)
    os.write(fd, f"{os.getpid()} not-{socket.gethostname()}".encode())
    print("holding", flush=True)
    time.sleep(1.5)
    sys.exit(0)
if mode == "stubborn":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
with exclusive_job(output):
    for stale in [output.name + ".tmp", output.name + ".work"]:
        (output.parent / stale).mkdir()
    (output.parent / f".{output.stem}.tmp{output.suffix}").write_text("half written")
    print("holding", flush=True)
    time.sleep(600)
"""


@contextlib.contextmanager
def job_holding(output: Path, mode: str = "running"):
    """A real process that holds the guard of ``output`` (and has begun its temporaries)."""
    process = subprocess.Popen(
        [sys.executable, "-c", HOLD_SCRIPT, str(output), mode], stdout=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout.readline() == "holding\n"
        yield process
    finally:
        process.kill()
        process.wait()
        process.stdout.close()


def names(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.iterdir())


def test_exclusive_job_stops_an_orphan_still_writing_the_output(tmp_path, caplog):
    output = tmp_path / "v1" / "sfm"
    with job_holding(output) as orphan, caplog.at_level(logging.INFO, logger="endodepth.atomic"):
        assert names(output.parent) == [".sfm.tmp", "sfm.lock", "sfm.tmp", "sfm.work"]
        with exclusive_job(output):
            assert orphan.wait(timeout=5) == -signal.SIGTERM
            assert names(output.parent) == ["sfm.lock"]  # the orphan's temporaries are gone
            assert (output.parent / "sfm.lock").read_text().split()[0] == str(os.getpid())
    assert f"stopping process {orphan.pid} (SIGTERM)" in caplog.text
    assert names(output.parent) == []  # no lock file left, and no output made


def test_exclusive_job_after_a_killed_job_removes_its_leftovers(tmp_path):
    output = tmp_path / "fold_p1" / "model.pt"
    with job_holding(output) as job:
        job.kill()
        job.wait()
    assert names(output.parent) == [
        ".model.tmp.pt",
        "model.pt.lock",
        "model.pt.tmp",
        "model.pt.work",
    ]
    start = time.monotonic()
    with exclusive_job(output):
        assert time.monotonic() - start < 1  # nothing to stop: the kernel let go of the lock
        assert names(output.parent) == ["model.pt.lock"]
    assert names(output.parent) == []


def test_exclusive_job_kills_an_orphan_that_ignores_sigterm(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "STOP_GRACE_S", 0.5)
    output = tmp_path / "v1" / "undistorted"
    with job_holding(output, "stubborn") as orphan, exclusive_job(output):
        assert orphan.wait(timeout=5) == -signal.SIGKILL


def test_exclusive_job_waits_for_a_job_of_another_host(tmp_path, caplog):
    output = tmp_path / "v1" / "undistorted"
    with job_holding(output, "elsewhere") as other:
        with caplog.at_level(logging.INFO, logger="endodepth.atomic"), exclusive_job(output):
            assert other.wait(timeout=5) == 0  # it ended by itself, not signalled
    assert f"waiting for process {other.pid} on not-" in caplog.text


# ---- the workflow: config and sheet checks at start, cross-video failures ---------------------
#
# All workflow cases share one working directory and one batch of Snakemake runs (the module
# fixture ``runs``, in the order below): v1 is built first, then the failing runs each say what
# they changed under v1's outputs, and the dry runs (config and sheet checks) what they changed
# under results/. Each case then asserts on its own run.


def tiny_workflow_config() -> dict:
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {
        "videos": "config/videos.tsv",
        "cameras": "config/cameras.tsv",
        "folds": {"test": ["p1"], "validation": ["p2"]},
    }
    config["calibration"]["min_views"] = 6
    config["sfm"]["first_octave"] = 0  # the rendered terrain, like the embedded cameras
    return config


SHEET_COLUMNS = ["video", "patient", "camera", "video_file"]
CAMERA_COLUMNS = ["camera", "calibration", "board_columns", "board_rows", "square_mm", "intrinsics"]
GOOD_ROWS = [["v1", "p1", "cam1", "data/v1.mp4"], ["v2", "p2", "cam1", "data/v2.mp4"]]
GOOD_CAMERAS = [
    ["cam1", "data/calib.mp4", "9", "6", "2.0", ""],
    ["cam2", "data/blank.mp4", "9", "6", "2.0", ""],
]


def write_table(path: Path, columns: list[str], rows: list[list[str]]) -> None:
    path.write_text("\n".join("\t".join(row) for row in [columns, *rows]) + "\n")


def write_case(workdir: Path, name: str, change: dict, videos=None, cameras=None, extra=()):
    """``config/NAME.yaml``: the tiny config with ``change`` (a section's keys), pointing at
    ``config/NAME.tsv`` (video rows ``videos``, columns + ``extra``) and
    ``config/NAME.cameras.tsv`` (camera rows ``cameras``) where given."""
    config = tiny_workflow_config()
    for section, values in change.items():
        config[section] = values if section == "folds" else config[section] | values
    if videos is not None:
        write_table(workdir / f"config/{name}.tsv", SHEET_COLUMNS + list(extra), videos)
        config["videos"] = f"config/{name}.tsv"
    if cameras is not None:
        write_table(workdir / f"config/{name}.cameras.tsv", CAMERA_COLUMNS, cameras)
        config["cameras"] = f"config/{name}.cameras.tsv"
    (workdir / f"config/{name}.yaml").write_text(yaml.safe_dump(config))


def with_config(name: str, *arguments: str) -> tuple[str, ...]:
    """``arguments`` then ``--configfile config/NAME.yaml`` (last: it takes several files)."""
    return (*arguments, "--configfile", f"config/{name}.yaml")


CONFIG_CASES = {
    "validation_is_test": (
        {"folds": {"test": ["p1"], "validation": ["p1"]}},
        [r"patients \['p1'\] are both test patients and validation subjects"],
    ),
    "test_without_validation": (
        {"folds": {"test": ["p1"], "validation": []}},
        [r"test patients \['p1'\] but no validation subject"],
    ),
    "frame_interval": ({"training": {"frame_interval": [30, 5]}}, [r"frame_interval is \[30, 5\]"]),
    "lr_order": (
        {"training": {"lr_min": 0.01, "lr_max": 0.001}},
        [r"lr_min \(0\.01\) exceeds lr_max"],
    ),
    "device": ({"training": {"device": "tpu9"}}, [r"training\.device is 'tpu9'"]),
    "epochs_type": (
        {"training": {"epochs": "ten"}},
        [r"epochs", r"'ten' is not of type 'integer'"],
    ),
    "unknown_key": ({"undistort": {"frame_stepp": 2}}, [r"frame_stepp"]),
}

# name: (video rows or None, extra video columns, camera rows or None, patterns); the message
# must also name the sheet: the camera sheet where the case gives camera rows, else the video one
SHEET_CASES = {
    "missing_video": (
        [["v1", "p1", "cam1", "data/nothere.mp4"], GOOD_ROWS[1]],
        [],
        None,
        [r"row 1 \(video v1\), column video_file: data/nothere\.mp4 does not exist"],
    ),
    "duplicate_id": (
        [GOOD_ROWS[0], GOOD_ROWS[0], GOOD_ROWS[1]],
        [],
        None,
        [r"video ids must be unique; repeated: \['v1'\]"],
    ),
    "path_in_id": (
        [["../../x", "p1", "cam1", "data/v1.mp4"], GOOD_ROWS[1]],
        [],
        None,
        [r"is invalid", r"row 1 \(video \.\./\.\./x\), column video: '\.\./\.\./x' does not match"],
    ),
    "shell_in_file": (
        [["v1", "p1", "cam1", "data/v1.mp4; touch pwned"], GOOD_ROWS[1]],
        [],
        None,
        [r"column video_file: data/v1\.mp4; touch pwned does not exist"],
    ),
    "unknown_camera": (
        [["v1", "p1", "cam9", "data/v1.mp4"], GOOD_ROWS[1]],
        [],
        None,
        [r"row 1 \(video v1\), column camera: cam9 is not in the camera sheet"],
    ),
    "empty_segment": (
        [GOOD_ROWS[0] + ["10", "5"], GOOD_ROWS[1] + ["", ""]],
        ["start", "end"],
        None,
        [r"row 1 \(video v1\), columns start and end: the segment \[10, 5\) is empty"],
    ),
    # one camera, two calibrations (the old sheet's calibration_video per row): now one
    # camera row, either a recording or an intrinsics file
    "camera_twice": (
        None,
        [],
        [GOOD_CAMERAS[0], ["cam1", "data/blank.mp4", "9", "6", "2.0", ""]],
        [r"camera ids must be unique; repeated: \['cam1'\]"],
    ),
    "recording_and_intrinsics": (
        None,
        [],
        [GOOD_CAMERAS[0][:5] + ["data/intrinsics.yaml"], GOOD_CAMERAS[1]],
        [r"row 1 \(camera cam1\), columns calibration and intrinsics: give exactly one"],
    ),
    "no_recording_nor_intrinsics": (
        None,
        [],
        [["cam1", "", "", "", "", ""], GOOD_CAMERAS[1]],
        [r"row 1 \(camera cam1\), columns calibration and intrinsics: give exactly one"],
    ),
    "missing_recording": (
        None,
        [],
        [["cam1", "data/gone.mp4", "9", "6", "2.0", ""], GOOD_CAMERAS[1]],
        [r"row 1 \(camera cam1\), column calibration: data/gone\.mp4 does not exist"],
    ),
    "ct_without_landmarks": (
        [GOOD_ROWS[0] + ["data/v1.mp4", ""], GOOD_ROWS[1] + ["", ""]],
        ["ct_surface", "landmarks"],
        None,
        [r"row 1 \(video v1\), column landmarks: the row names a ct_surface file but no landmarks"],
    ),
    "removed_landmarks": (
        [GOOD_ROWS[0] + ["data/v1.mp4", "data/removed.csv"], GOOD_ROWS[1] + ["", ""]],
        ["ct_surface", "landmarks"],
        None,
        [r"row 1 \(video v1\), column landmarks: data/removed\.csv does not exist"],
    ),
    "unknown_test_patient": (
        [["v1", "p9", "cam1", "data/v1.mp4"], GOOD_ROWS[1]],
        [],
        None,
        [r"folds\.test: patients \['p1'\] are not in the video sheet"],
    ),
}

BAD_VIDEOS = ["empty", "fake", "cut", "noboard"]
BAD_VIDEO_ROWS = [
    ["empty", "p2", "cam1", "data/empty.mp4"],
    ["fake", "p2", "cam1", "data/fake.mp4"],
    ["cut", "p2", "cam1", "data/cut.mp4"],
    ["noboard", "p2", "cam2", "data/v2.mp4"],
]
V1 = ("results/videos/v1",)


def make_workdir(root: Path) -> None:
    """Data (good and bad videos, an intrinsics file) and the configs and sheets of every case."""
    for folder in ["data", "config"]:
        (root / folder).mkdir()
    write_video(root / "data/v1.mp4", render_terrain(16, seed=7).frames, 10)
    write_video(root / "data/v2.mp4", render_terrain(16, seed=8).frames, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    write_video(root / "data/blank.mp4", np.full((8, 200, 240, 3), 120, np.uint8), 10)
    noise = np.random.default_rng(1).integers(0, 255, (8, 200, 240, 3), dtype=np.uint8)
    write_video(root / "data/noise.mp4", noise, 10)
    (root / "data/empty.mp4").write_bytes(b"")
    (root / "data/fake.mp4").write_text("not a video\n" * 50)
    data = (root / "data/v2.mp4").read_bytes()
    (root / "data/cut.mp4").write_bytes(data[: len(data) // 3])
    intrinsics = {"width": 240, "height": 200, "fx": 150.0, "fy": 150.0, "cx": 120, "cy": 100}
    (root / "data/intrinsics.yaml").write_text(yaml.safe_dump(intrinsics | {"distortion": [0] * 5}))
    (root / "config/config.yaml").write_text(yaml.safe_dump(tiny_workflow_config()))
    write_table(root / "config/videos.tsv", SHEET_COLUMNS, GOOD_ROWS)
    write_table(root / "config/cameras.tsv", CAMERA_COLUMNS, GOOD_CAMERAS)
    write_case(root, "bad_videos", {}, GOOD_ROWS + BAD_VIDEO_ROWS)
    write_case(root, "noise", {}, GOOD_ROWS + [["noise", "p2", "cam1", "data/noise.mp4"]])
    write_case(root, "v3", {}, GOOD_ROWS + [["v3", "p2", "cam1", "data/v1.mp4"]])
    write_case(root, "changed", {"undistort": {"mask_erosion_px": 5}})
    for name, (change, _) in CONFIG_CASES.items():
        write_case(root, f"config_{name}", change)
    for name, (videos, extra, cameras, _) in SHEET_CASES.items():
        write_case(root, f"sheet_{name}", {}, videos, cameras, extra)


def workflow_runs() -> list[Run]:
    """The batch, in order: build v1, the failing runs, then the dry runs."""
    bad_targets = [f"results/videos/{v}/undistorted" for v in ["v2", *BAD_VIDEOS]]
    v1_undistorted = "results/videos/v1/undistorted"
    runs = [
        Run("build_v1", (v1_undistorted,), V1),
        Run("bad_videos", with_config("bad_videos", "--keep-going", *bad_targets), V1),
        Run("failing_sfm", with_config("noise", "results/videos/noise/sfm_quality.tsv"), V1),
        Run("disk_full", with_config("v3", "results/videos/v3/undistorted"), V1, 60_000),
        Run("after_disk_full", with_config("v3", "-n", "results/videos/v3/undistorted"), V1),
        Run("params_unchanged", ("--list-changes", "params", v1_undistorted)),
        Run("params_changed", with_config("changed", "--list-changes", "params", v1_undistorted)),
        Run("warning", ("-n", v1_undistorted)),
    ]
    for name in [f"config_{case}" for case in CONFIG_CASES] + [f"sheet_{c}" for c in SHEET_CASES]:
        runs.append(Run(name, with_config(name, "-n", v1_undistorted), ("results", "pwned")))
    return runs


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, dict[str, RunResult]]:
    """The shared working directory and the results of :func:`workflow_runs` on it."""
    workdir = tmp_path_factory.mktemp("faults")
    make_workdir(workdir)
    results = snakemake_runs(workdir, workflow_runs())
    built = results["build_v1"]
    assert built.returncode == 0, built.stderr[-3000:]
    # the watch sees what a run writes (else "changed == []" below could not fail)
    assert "results/videos/v1/undistorted/camera.json" in built.changed
    return workdir, results


def failed_with(result: RunResult, *patterns: str) -> None:
    assert result.returncode != 0
    text = result.stdout + result.stderr
    for pattern in patterns:
        assert re.search(pattern, text), f"{pattern!r} not in:\n{text[-3000:]}"


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_config_error_stops_the_run_at_start(runs, case):
    workdir, results = runs
    result = results[f"config_{case}"]
    failed_with(result, *CONFIG_CASES[case][1])
    assert result.changed == []


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(SHEET_CASES))
def test_sheet_error_stops_the_run_at_start(runs, case):
    workdir, results = runs
    _, _, cameras, patterns = SHEET_CASES[case]
    sheet = f"config/sheet_{case}.cameras.tsv" if cameras else f"config/sheet_{case}.tsv"
    result = results[f"sheet_{case}"]
    failed_with(result, re.escape(sheet), *patterns)
    assert result.changed == []  # nothing under results/, no pwned file


@pytest.mark.slow
def test_test_video_without_ct_is_said_loudly(runs):
    workdir, results = runs
    result = results["warning"]
    assert result.returncode == 0, result.stderr[-2000:]
    text = result.stdout + result.stderr
    assert "WARNING: test video v1 (fold_p1) has no ct_surface and landmarks" in text


@pytest.mark.slow
def test_bad_videos_fail_alone_with_keep_going(runs):
    workdir, results = runs
    result = results["bad_videos"]
    assert result.returncode != 0
    assert len(list((workdir / "results/videos/v2/undistorted/images").glob("*.png"))) == 16
    for video in BAD_VIDEOS:
        assert not (workdir / f"results/videos/{video}/undistorted").exists(), video
    assert not (workdir / "results/cameras/cam2/calibration.json").exists()
    logs = workdir / "logs"
    assert "data/empty.mp4" in (logs / "undistort/empty.log").read_text()
    assert "data/fake.mp4 cannot be opened" in (logs / "undistort/fake.log").read_text()
    assert "data/cut.mp4" in (logs / "undistort/cut.log").read_text()
    assert list((workdir / "results").rglob("*.lock")) == []  # every job let go of its guard
    calibration = (logs / "calibrate/cam2.log").read_text()
    assert "data/blank.mp4: the 9x6 checkerboard was found in 0 of 8 frames" in calibration
    assert result.changed == []  # v1's outputs untouched


@pytest.mark.slow
def test_failing_sfm_without_keep_going_stops_and_touches_nothing_else(runs):
    """SfM of noise fails; without --keep-going the run stops, v1's outputs stay as they were."""
    workdir, results = runs
    result = results["failing_sfm"]
    failed_with(result, r"rule sfm")
    assert (
        "results/videos/noise/undistorted: SfM registered"
        in (workdir / "logs/sfm/noise.log").read_text()
    )
    assert not (workdir / "results/videos/noise/sfm").exists()
    assert not (workdir / "results/videos/noise/sfm_quality.tsv").exists()
    assert (workdir / "results/videos/noise/undistorted/camera.json").is_file()
    assert result.changed == []


@pytest.mark.slow
def test_disk_full_fails_undistort_and_the_rerun_redoes_it(runs):
    workdir, results = runs
    result = results["disk_full"]
    failed_with(result, r"rule undistort")
    log = (workdir / "logs/undistort/v3.log").read_text()
    assert re.search(r"writing the image .*/images/0000\d\d\.png failed \(disk full", log)
    assert not (workdir / "results/videos/v3/undistorted").exists()
    assert list((workdir / "results/videos/v3").glob(".undistorted*")) == []
    dry = results["after_disk_full"]
    assert dry.returncode == 0 and "rule undistort:" in dry.stdout
    assert result.changed == [] and dry.changed == []


@pytest.mark.slow
def test_list_changes_params_lists_only_changed_outputs(runs):
    workdir, results = runs
    unchanged, changed = results["params_unchanged"], results["params_changed"]
    assert unchanged.returncode == 0, unchanged.stderr[-2000:]
    assert "results/" not in unchanged.stdout
    assert changed.returncode == 0, changed.stderr[-2000:]
    assert changed.stdout.split() == ["results/videos/v1/undistorted"]
