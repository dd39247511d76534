"""End-to-end on a real Slurm: the training-data chain of a tiny config through ``profiles/slurm``.

Runs ``snakemake --profile profiles/slurm`` (the official snakemake-executor-plugin-slurm) on
one rendered video and its checkerboard video, and the same config locally; checks that every
job went through ``sbatch`` (the plugin's Slurm log of each job, and Slurm's own record of the
job as COMPLETED) and that both runs wrote the same files, byte for byte. Needs a running Slurm
(``envs/slurm-local.sh`` sets one up on this machine); ``make test-cluster`` runs both. Marked
``cluster`` (excluded from the default pytest run) and ``slow``.
"""

import hashlib
import re
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml
from test_workflow_training_data import CAMERAS, write_sheet
from training_data_scene import render_checkerboard, render_terrain
from workflow_runner import REPOSITORY, snakemake

from endodepth.video import write_video

pytestmark = [pytest.mark.cluster, pytest.mark.slow]

TARGET = "results/videos/v1/sparse_stats.tsv"
RULES = ["calibrate", "undistort", "sfm", "filter_points", "smooth_visibility", "sparse_data"]


def tiny_workdir(root: Path) -> Path:
    """One 24-frame rendered video and its checkerboard video, the default config otherwise."""
    (root / "data").mkdir(parents=True)
    (root / "config").mkdir()
    write_video(root / "data/v1.mp4", render_terrain(24, seed=7).frames, 10)
    write_video(root / "data/calib.mp4", render_checkerboard(20, seed=2), 10)
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config |= {"videos": "config/videos.tsv", "folds": {"test": ["p1"], "validation": ["p2"]}}
    config["calibration"]["min_views"] = 6
    config["sfm"]["first_octave"] = 0  # the rendered terrain, like the embedded cameras
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    (root / "config/cameras.tsv").write_text("\n".join(CAMERAS[:2]) + "\n")
    write_sheet(root, ["v1\tp1\tcam1\tdata/v1.mp4\t\t", "v2\tp2\tcam1\tdata/v1.mp4\t\t"])
    return root


def snakemake_on_slurm(workdir: Path, *arguments: str) -> subprocess.CompletedProcess:
    """``snakemake --profile profiles/slurm`` on ``workdir``, with the workflow profile
    ``profiles/default`` as from the repository root.

    Slurm's status is read with squeue (``envs/slurm-local.sh`` keeps finished jobs an hour),
    because sacct needs slurmdbd; the jobs' Slurm logs are kept for the checks.
    """
    command = [sys.executable, "-m", "snakemake", "-s", str(REPOSITORY / "workflow/Snakefile")]
    command += ["--directory", str(workdir), "--configfile", str(workdir / "config/config.yaml")]
    command += ["--profile", str(REPOSITORY / "profiles/slurm"), "--jobs", "2"]
    command += ["--workflow-profile", str(REPOSITORY / "profiles/default")]
    command += ["--slurm-status-command", "squeue", "--slurm-keep-successful-logs"]
    command += ["--slurm-init-seconds-before-status-checks", "5", *arguments]
    return subprocess.run(command, capture_output=True, text=True, cwd=workdir, timeout=2400)


def slurm_states(job_ids: list[str]) -> dict[str, str]:
    """Slurm's record of each job: sacct, or the job-completion log (``sacct -c``) without
    slurmdbd."""
    fields = ["--parsable2", "--noheader", "--format=JobIdRaw,State", "-j", ",".join(job_ids)]
    result = subprocess.run(["sacct", "-X", *fields], capture_output=True, text=True)
    if result.returncode != 0:
        result = subprocess.run(["sacct", "-c", *fields], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return dict(line.split("|")[:2] for line in result.stdout.split())


WALL_TIMES = ["matching_s", "mapping_s", "sfm_s"]
"""The columns of ``sfm_quality.tsv`` that hold the clock's seconds, which differ run to run."""


def content(path: Path) -> bytes:
    """A file's bytes; for ``sfm_quality.tsv`` its table without the wall-time columns."""
    if path.name != "sfm_quality.tsv":
        return path.read_bytes()
    table = pd.read_csv(path, sep="\t").drop(columns=WALL_TIMES)
    return table.to_csv(sep="\t", index=False).encode()


def checksums(workdir: Path) -> dict[str, str]:
    """SHA-256 of every file under ``results/`` (:func:`content`), by path relative to the
    workdir."""
    files = sorted(p for p in (workdir / "results").rglob("*") if p.is_file())
    return {str(p.relative_to(workdir)): hashlib.sha256(content(p)).hexdigest() for p in files}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """The same tiny config run locally and through Slurm, with their wall times."""
    local = tiny_workdir(tmp_path_factory.mktemp("local"))
    cluster = tiny_workdir(tmp_path_factory.mktemp("slurm"))
    start = time.perf_counter()
    result = snakemake(local, TARGET)
    local_s = time.perf_counter() - start
    assert result.returncode == 0, result.stderr[-3000:]
    start = time.perf_counter()
    on_slurm = snakemake_on_slurm(cluster, TARGET)
    slurm_s = time.perf_counter() - start
    assert on_slurm.returncode == 0, on_slurm.stderr[-5000:]
    print(f"tiny config: local {local_s:.0f} s, through Slurm {slurm_s:.0f} s")
    return {"local": local, "slurm": cluster, "output": on_slurm.stdout + on_slurm.stderr}


def test_every_job_went_through_sbatch(runs):
    submitted = re.findall(
        r"Job \d+ has been submitted with SLURM jobid (\d+) \(log: (\S+?)\)", runs["output"]
    )
    assert len(submitted) == len(RULES), runs["output"][-3000:]
    logs = [Path(log) for _, log in submitted]
    assert all(log.is_file() for log in logs)
    for rule in RULES:
        assert any(f"rule_{rule}" in log.parts for log in logs), rule
    states = slurm_states([job_id for job_id, _ in submitted])
    assert states == {job_id: "COMPLETED" for job_id, _ in submitted}


def test_outputs_equal_a_local_run(runs):
    local, cluster = checksums(runs["local"]), checksums(runs["slurm"])
    assert TARGET in local
    assert local == cluster
