"""Smoke test of the benchmarks of ``bench/`` (not of ``bench/experiments/``): each runs, as its
user runs it, on one run of the test configuration ``.test/`` (fold p3's model and every video's
training data; c1 is its validation subject, so the development subject of the tuning benches)
with small arguments, exits with 0 and prints its table. The numbers are not checked: no test
asserts a time (docs/architecture.md, "Tests and benchmarks"). The benchmarks of the real sinus
frames skip where ``../shared/data/real_sinus_dev`` is not there.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from workflow_runner import REPOSITORY, snakemake

pytestmark = pytest.mark.slow

BENCH = REPOSITORY / "bench"
SHARED = Path(os.environ.get("ENDODEPTH_SHARED", REPOSITORY.parent / "shared"))
REAL_FRAMES = SHARED / "data" / "real_sinus_dev"
needs_real_frames = pytest.mark.skipif(
    not REAL_FRAMES.is_dir(), reason=f"real frames not found at {REAL_FRAMES}"
)

GENERATED = ["results", "logs", "benchmarks", ".snakemake"]
TARGETS = ["results/fold_p3/model.pt", "results/videos/p3/sparse"]
"""Fold p3's model (trained on p1, validated on c1) and p3's sparse data: every video's
training data, for the benchmarks that train a fold of their own."""


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """The working directory of one ``.test`` run (a copy of ``.test/``) up to :data:`TARGETS`."""
    folder = tmp_path_factory.mktemp("bench") / ".test"
    shutil.copytree(REPOSITORY / ".test", folder, ignore=shutil.ignore_patterns(*GENERATED))
    result = snakemake(folder, *TARGETS)
    assert result.returncode == 0, result.stderr[-4000:]
    return folder


def bench(script: str, *arguments) -> str:
    """The standard output of ``python bench/SCRIPT ARGUMENTS`` run in the repository root,
    after checking that it exited with 0."""
    command = [sys.executable, str(BENCH / script), *map(str, arguments)]
    result = subprocess.run(command, cwd=REPOSITORY, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, (
        f"{script} exited with {result.returncode}:\n{result.stderr[-3000:]}"
    )
    return result.stdout


def json_rows(output: str) -> list[dict]:
    return [json.loads(line) for line in output.splitlines() if line.startswith("{")]


def tsv_rows(output: str) -> list[dict]:
    lines = output.strip().splitlines()
    header = lines[0].split("\t")
    return [dict(zip(header, line.split("\t"), strict=True)) for line in lines[1:]]


def test_pipeline_times(root):
    output = bench("pipeline_times.py", root / "benchmarks")
    assert "sfm_features" in output and "train" in output
    assert output.splitlines()[-1].startswith("total wall")


def test_study_flops(root):
    output = bench("study_flops.py", "--configs", root / "config/config.yaml", "--tflops", 1, 10)
    rows = tsv_rows(output)
    assert [row["effective_tflops"] for row in rows] == ["1.0", "10.0"]
    assert float(rows[0]["gflop_per_pair"]) > 0


def test_inference(root):
    model = root / "results/fold_p3/model.pt"
    arguments = ["--config", root / "config/config.yaml", "--model", model]
    output = bench("inference.py", *arguments, "--frames", 3, "--threads", 1)
    assert "predict_depth, one frame at a time:" in output
    assert "predict_depths, batches of" in output


def test_training_step(root):
    config = root / "config/config.yaml"
    arguments = ["--root", root, "--configs", config, "--steps", 2, "--warmup", 1]
    # no DataLoader worker: on a loaded machine a worker may fall behind two steps and trip
    # the benchmark's own data-wait check (exit 1), which is not what this test is about
    output = bench(
        "training_step.py", *arguments, "--threads", 1, "--set", "training.num_workers=0"
    )
    (row,) = tsv_rows(output)
    assert row["data"] == "results/videos/*/sparse"  # the run's sparse data, through --root
    assert float(row["pairs_per_s"]) > 0


def test_network_step(root):
    arguments = ["--config", root / "config/config.yaml", "--threads", 1, "--batch", 2]
    (row,) = json_rows(bench("network_step.py", *arguments, "--repeats", 1, "--no-compile"))
    assert row["images"] == [2, 3, 64, 96] and row["eager_s"] > 0


def test_training_variants(root, tmp_path):
    arguments = ["--root", root, "--test", "c1", "--out", tmp_path / "variant", "--threads", 1]
    (row,) = tsv_rows(bench("training_variants.py", *arguments))
    assert row["set"] == "(config)"
    assert {"best_val_loss", "c1_sfm_abs_rel", "c1_dense_abs_rel"} <= row.keys()
    assert (tmp_path / "variant/model.pt").is_file()


def test_constant_depth(root):
    output = bench("constant_depth.py", "--results", root / "results", "--videos", "c1")
    rows = tsv_rows(output)
    assert [(row["video"], row["scaling"]) for row in rows] == [
        ("c1", "depth_scaling"),
        ("c1", "median"),
    ]


def test_training_data_quality(root, tmp_path):
    out = tmp_path / "quality.tsv"
    arguments = ["--root", root, "--validation", "c1", "--out", out]
    output = bench("training_data_quality.py", *arguments)
    summary = json.loads(output[output.index('{\n "summary"') :])["summary"]
    assert summary["registered_fraction"]["worst"] > 0
    assert list(pd.read_csv(out, sep="\t")["video"]) == ["c1"]  # the development video only


def test_sfm_synthetic(root):
    output = bench("sfm_synthetic.py", "--root", root, "--videos", "c1", "--threads", 2)
    (row,) = json_rows(output)
    assert row["video"] == "c1" and row["registered"] > 0


def test_sfm_determinism(root):
    folder = root / "results/videos/c1/undistorted"
    output = bench("sfm_determinism.py", folder, "--frames", 10, "--repeats", 1)
    for mode in ["deterministic, 1 thread", "deterministic, 2 threads", "not deterministic"]:
        assert mode in output
    assert "distinct_models" in output


def test_synthesize(root):
    output = bench("synthesize.py", "c1", "--config", root / "config/config.yaml")
    assert output.startswith("c1: 40 frames")
    assert "render video" in output and "video rendering" in output


@needs_real_frames
def test_sim_to_real(root):
    model = root / "results/fold_p3/model.pt"
    arguments = ["--model", model, "--data", REAL_FRAMES, "--frames", 3]
    output = bench("sim_to_real.py", *arguments, "--height", 64, "--width", 96)
    assert "mean over 3 frames" in output
    assert "model_abs_rel" in output and "constant_abs_rel" in output


@needs_real_frames
def test_sfm_real():
    arguments = ["--folder", REAL_FRAMES, "--width", 320, "--frames", 12, "--threads", 2]
    (row,) = json_rows(bench("sfm_real.py", *arguments))
    assert row["frames"] == 12 and row["registered"] > 0
