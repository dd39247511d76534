"""The first fold of a config as the workflow forms it (``endodepth.folds.fold_videos``), and the
bench scripts' ``--set section.key=value`` overrides of a config."""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import yaml

from endodepth.folds import Fold, development_patients, fold_videos
from endodepth.sheets import read_sheet

ROOT = Path(__file__).resolve().parents[1]


def video_sheet(config: dict) -> pd.DataFrame:
    """The config's video sheet, indexed by video id, read as the workflow reads it."""
    schema = yaml.safe_load((ROOT / "workflow/schemas/videos.schema.yaml").read_text())
    return read_sheet(ROOT / config["videos"], schema, "videos")


def first_fold(config: dict) -> Fold:
    """The fold of the config's first test patient."""
    folds = config["folds"]
    return fold_videos(video_sheet(config), folds["test"][0], folds["validation"])


def sparse_folders(videos: list[str]) -> list[Path]:
    """The workflow's sparse-data folders (``results/videos/{video}/sparse``) of ``videos``."""
    return [ROOT / "results" / "videos" / video / "sparse" for video in videos]


def with_overrides(config: dict, settings: list[str]) -> dict:
    """``config`` with each ``section.key=value`` (YAML value) set."""
    for setting in settings:
        name, _, value = setting.partition("=")
        section, _, key = name.partition(".")
        if section not in config or not key:
            raise SystemExit(f"--set {setting}: expected section.key=value with a config section")
        config[section][key] = yaml.safe_load(value)
    return config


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


def development_only(config: dict, patients: list[str], final_evaluation: bool) -> None:
    """Stop unless every patient of ``patients`` is a development patient of the config's sheet
    (a validation subject or a ``role: development`` video's patient), or the caller says that
    this is a final evaluation: a tuning bench never looks at a test patient (docs/protocol.md)."""
    allowed = development_patients(video_sheet(config), config["folds"]["validation"])
    refused = [patient for patient in patients if patient not in allowed]
    if refused and not final_evaluation:
        raise SystemExit(
            f"{refused} are not development patients ({allowed}); settings are chosen on "
            "development data only (docs/protocol.md). Pass --final-evaluation if this run "
            "evaluates a final setting on test data."
        )
