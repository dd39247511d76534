"""Runs the repository's workflow in a test's working directory (for the workflow tests)."""

import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def snakemake(
    workdir: Path, *arguments: str, timeout: int = 1200, **run_options
) -> subprocess.CompletedProcess:
    """``snakemake --cores 2 ARGUMENTS`` on ``workdir`` with its ``config/config.yaml``;
    ``run_options`` go to ``subprocess.run`` (e.g. ``preexec_fn``)."""
    command = [sys.executable, "-m", "snakemake", "-s", str(REPOSITORY / "Snakefile")]
    command += ["--directory", str(workdir), "--configfile", str(workdir / "config/config.yaml")]
    command += ["--cores", "2", *arguments]
    return subprocess.run(
        command, capture_output=True, text=True, cwd=workdir, timeout=timeout, **run_options
    )
