"""The first fold of a config as the workflow forms it (``endodepth.folds.fold_videos``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from endodepth.folds import Fold, fold_videos

ROOT = Path(__file__).resolve().parents[1]


def video_sheet(config: dict) -> pd.DataFrame:
    """The config's video sheet, indexed by video id."""
    sheet = pd.read_csv(ROOT / config["videos"], sep="\t", dtype=str, keep_default_na=False)
    return sheet.set_index("video", drop=False)


def first_fold(config: dict) -> Fold:
    """The fold of the config's first test patient."""
    folds = config["folds"]
    return fold_videos(video_sheet(config), folds["test"][0], folds["validation"])


def sparse_folders(videos: list[str]) -> list[Path]:
    """The workflow's sparse-data folders (``results/videos/{video}/sparse``) of ``videos``."""
    return [ROOT / "results" / "videos" / video / "sparse" for video in videos]
