"""The workflow's conda env (envs/endodepth.yaml) installs what ``make setup`` installs: every
runtime pin of envs/requirements.txt and the torch of envs/setup.sh, each at the same version,
from a file that works once Snakemake has copied it (no include of another file)."""

import re

import yaml
from workflow_runner import REPOSITORY

ENVS = REPOSITORY / "envs"
DEVELOPMENT_TOOLS = {"pytest", "ruff", "snakefmt"}
"""Pins of envs/requirements.txt the rules do not run: left out of the conda env."""


def pins(lines: list[str]) -> dict[str, str]:
    """``name==version`` lines by lower-case name (options and comments skipped)."""
    found = {}
    for line in lines:
        line = line.split("#")[0].strip()
        if line and not line.startswith("-"):
            name, version = line.split("==")
            found[name.strip().lower()] = version.strip()
    return found


def conda_env() -> dict:
    return yaml.safe_load((ENVS / "endodepth.yaml").read_text())


def pip_section(env: dict) -> list[str]:
    sections = [d["pip"] for d in env["dependencies"] if isinstance(d, dict)]
    assert len(sections) == 1, "one pip section"
    return sections[0]


def test_every_runtime_pin_is_in_the_conda_env_at_the_same_version():
    required = pins((ENVS / "requirements.txt").read_text().splitlines())
    assert DEVELOPMENT_TOOLS <= required.keys()
    setup = (ENVS / "setup.sh").read_text()
    torch = re.findall(r"pip install [^\n]*\btorch==(\S+)", setup)
    assert len(torch) == 1, "envs/setup.sh installs one pinned torch"
    expected = {name: v for name, v in required.items() if name not in DEVELOPMENT_TOOLS}
    assert pins(pip_section(conda_env())) == expected | {"torch": torch[0]}


def test_the_env_is_self_contained_with_the_cpu_torch_and_libusb():
    env = conda_env()
    pip = pip_section(env)
    options = [line for line in pip if line.startswith("-")]
    assert options == ["--extra-index-url https://download.pytorch.org/whl/cpu"]
    assert "libusb" in env["dependencies"]
    assert "python=3.11" in env["dependencies"]
    assert "conda-forge" in env["channels"]
