"""Runs the repository's workflow in a test's working directory (for the workflow tests)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def snakemake_arguments(workdir: Path, *arguments: str) -> list[str]:
    """The arguments after ``snakemake``: the repository's Snakefile and workflow profile
    (``profiles/default``, which Snakemake finds by itself only from the repository root) on
    ``workdir`` with its ``config/config.yaml``, two cores, then ``arguments``."""
    command = ["-s", str(REPOSITORY / "workflow/Snakefile"), "--directory", str(workdir)]
    command += ["--workflow-profile", str(REPOSITORY / "profiles/default")]
    command += ["--configfile", str(workdir / "config/config.yaml")]
    return command + ["--cores", "2", *arguments]


def snakemake(
    workdir: Path, *arguments: str, timeout: int = 1200, **run_options
) -> subprocess.CompletedProcess:
    """``snakemake --cores 2 ARGUMENTS`` on ``workdir`` with its ``config/config.yaml``;
    ``run_options`` go to ``subprocess.run`` (e.g. ``preexec_fn``)."""
    command = [sys.executable, "-m", "snakemake", *snakemake_arguments(workdir, *arguments)]
    return subprocess.run(
        command, capture_output=True, text=True, cwd=workdir, timeout=timeout, **run_options
    )


@dataclass(frozen=True)
class Run:
    """One command line of :func:`snakemake_runs`: ``snakemake`` with :func:`snakemake_arguments`
    of ``arguments``; ``watch``: folders or files (relative to the workdir) whose changes during this run
    are reported; ``file_size_limit``: ``RLIMIT_FSIZE`` in bytes for the run and its jobs (a full
    disk) or ``None``."""

    name: str
    arguments: tuple[str, ...]
    watch: tuple[str, ...] = ()
    file_size_limit: int | None = None


@dataclass(frozen=True)
class RunResult:
    """Exit status and output of one :class:`Run`; ``changed``: paths under its ``watch``
    folders (relative to the workdir) created, modified or removed during the run."""

    returncode: int
    stdout: str
    stderr: str
    changed: list[str] = field(default_factory=list)


# Imports the Snakemake CLI and the Snakefile's heavy modules (torch) once, then runs each
# command line in a forked child: the real `snakemake` entry point, in a fresh process state,
# without paying the interpreter start and the imports per run.
_DRIVER = r"""
import json, os, resource, sys
from pathlib import Path

import snakemake.cli
import endodepth.learning.training  # noqa: F401 (torch, imported by the Snakefile)

workdir, folder, runs = json.loads(sys.argv[1])

def snapshot(roots):
    found = {}
    for root in roots:
        root = Path(workdir, root)
        for path in [root, *sorted(root.rglob("*"))]:
            try:
                found[str(path.relative_to(workdir))] = path.lstat().st_mtime_ns
            except FileNotFoundError:
                pass
    return found

results = {}
for run in runs:
    before = snapshot(run["watch"])
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.chdir(workdir)
            for fd, suffix in [(1, "out"), (2, "err")]:
                os.dup2(os.open(f"{folder}/{run['name']}.{suffix}", os.O_WRONLY | os.O_CREAT), fd)
            if run["file_size_limit"] is not None:
                limit = run["file_size_limit"]
                resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
            snakemake.cli.main(run["arguments"])
        except SystemExit as exit:
            code = exit.code if isinstance(exit.code, int) else 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    after = snapshot(run["watch"])
    changed = sorted(p for p in before.keys() | after.keys() if before.get(p) != after.get(p))
    results[run["name"]] = {"returncode": os.waitstatus_to_exitcode(status), "changed": changed}
Path(folder, "results.json").write_text(json.dumps(results))
"""


def snakemake_runs(workdir: Path, runs: list[Run], timeout: int = 3600) -> dict[str, RunResult]:
    """Run ``runs`` one after the other on ``workdir``, as :func:`snakemake` would, in one
    process that imports Snakemake and torch once (each run in a forked child); results by
    name."""
    names = [run.name for run in runs]
    assert len(set(names)) == len(names), f"run names repeat: {names}"
    with tempfile.TemporaryDirectory() as folder:
        request = [
            str(workdir),
            folder,
            [
                {
                    "name": run.name,
                    "arguments": snakemake_arguments(workdir, *run.arguments),
                    "watch": list(run.watch),
                    "file_size_limit": run.file_size_limit,
                }
                for run in runs
            ],
        ]
        driver = subprocess.run(
            [sys.executable, "-c", _DRIVER, json.dumps(request)],
            capture_output=True,
            text=True,
            cwd=workdir,
            timeout=timeout,
        )
        assert driver.returncode == 0, driver.stderr[-3000:]
        statuses = json.loads(Path(folder, "results.json").read_text())
        return {
            name: RunResult(
                returncode=status["returncode"],
                stdout=Path(folder, f"{name}.out").read_text(),
                stderr=Path(folder, f"{name}.err").read_text(),
                changed=status["changed"],
            )
            for name, status in statuses.items()
        }
