"""What the bench scripts share (a module, not a benchmark): the folds of a config as the workflow
forms them (``endodepth.folds.fold_videos``), the options ``--root``, ``--configs``, ``--set``
and ``--final-evaluation``, and the protocol's check that a tuning bench looks at development
patients only (docs/protocol.md).

A config's paths (``videos``, ``cameras``, a sheet's ``truth`` column) and ``results/`` are
relative to the workflow's working directory, ``--root``: by default the repository root, as
for ``snakemake`` run there; ``--root .test`` for a run of ``snakemake --directory .test``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import yaml

from endodepth.folds import Fold, development_patients, fold_videos
from endodepth.sheets import read_sheet

ROOT = Path(__file__).resolve().parents[1]
"""The repository root: the default working directory, and where the schemas are."""


def add_root_option(parser: argparse.ArgumentParser) -> None:
    """``--root``: the workflow's working directory (default: the repository root)."""
    parser.add_argument(
        "--root",
        type=Path,
        default=ROOT,
        help="the workflow's working directory: the config's paths and results/ are relative "
        "to it (default: the repository root)",
    )


def read_config_sheet(config: dict, name: str, root: Path = ROOT) -> pd.DataFrame:
    """The config's sheet ``name`` (``videos`` or ``cameras``) under ``root``, read as the
    workflow reads it (schema defaults filled in)."""
    schema = yaml.safe_load((ROOT / f"workflow/schemas/{name}.schema.yaml").read_text())
    return read_sheet(root / config[name], schema, name)


def video_sheet(config: dict, root: Path = ROOT) -> pd.DataFrame:
    """The config's video sheet, indexed by video id, read as the workflow reads it."""
    return read_config_sheet(config, "videos", root)


def first_fold(config: dict, root: Path = ROOT) -> Fold:
    """The fold of the config's first test patient."""
    folds = config["folds"]
    return fold_videos(video_sheet(config, root), folds["test"][0], folds["validation"])


def sparse_folders(videos: list[str], root: Path = ROOT) -> list[Path]:
    """The workflow's sparse-data folders (``results/videos/{video}/sparse``) of ``videos``."""
    return [root / "results" / "videos" / video / "sparse" for video in videos]


def with_overrides(config: dict, settings: list[str]) -> dict:
    """``config`` with each ``section.key=value`` (YAML value) set."""
    for setting in settings:
        name, _, value = setting.partition("=")
        section, _, key = name.partition(".")
        if section not in config or not key:
            raise SystemExit(f"--set {setting}: expected section.key=value with a config section")
        config[section][key] = yaml.safe_load(value)
    return config


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE``, repeatable: one ``sfm`` config key with a YAML value (the SfM
    benchmarks; the others take ``section.key=value``, :func:`with_overrides`)."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")


def sfm_overrides(items: list[str]) -> dict:
    """``["clahe_clip_limit=0", ...]`` -> ``{"clahe_clip_limit": 0, ...}`` (YAML values)."""
    return {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in items)}


def add_configs_option(parser: argparse.ArgumentParser) -> None:
    """``--configs``: the config files to measure, by default the CPU and the paper config."""
    parser.add_argument(
        "--configs",
        nargs="+",
        type=Path,
        default=[ROOT / "config" / "config.yaml", ROOT / "config" / "paper.yaml"],
    )


def add_final_evaluation_option(parser: argparse.ArgumentParser) -> None:
    """``--final-evaluation``: allow a test patient (docs/protocol.md)."""
    parser.add_argument(
        "--final-evaluation",
        action="store_true",
        help="allow test patients: this run is a final evaluation, not a choice of a setting",
    )


def development_only(
    config: dict, patients: list[str], final_evaluation: bool, root: Path = ROOT
) -> None:
    """Stop unless every patient of ``patients`` is a development patient of the config's sheet
    (a validation subject or a ``role: development`` video's patient), or the caller says that
    this is a final evaluation: a tuning bench never looks at a test patient (docs/protocol.md)."""
    allowed = development_patients(video_sheet(config, root), config["folds"]["validation"])
    refused = [patient for patient in patients if patient not in allowed]
    if refused and not final_evaluation:
        raise SystemExit(
            f"{refused} are not development patients ({allowed}); settings are chosen on "
            "development data only (docs/protocol.md). Pass --final-evaluation if this run "
            "evaluates a final setting on test data."
        )
