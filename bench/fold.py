"""The first fold of a config as the workflow forms it (``workflow/rules/common.smk``).

Training videos: all but the test patient's and the validation subjects'; validation videos:
the validation subjects'; the test video: the test patient's first.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Fold:
    training: list[str]
    validation: list[str]
    test: pd.Series
    """The test video's sheet row."""

    @staticmethod
    def sparse_folders(videos: list[str]) -> list[Path]:
        return [ROOT / "results" / "videos" / video / "sparse" for video in videos]


def first_fold(config: dict) -> Fold:
    sheet = pd.read_csv(ROOT / config["videos"], sep="\t", dtype=str, keep_default_na=False)
    test, validation = config["folds"]["test"][0], config["folds"]["validation"]
    held_out = sheet["patient"].isin([test, *validation])
    return Fold(
        training=sheet.loc[~held_out, "video"].tolist(),
        validation=sheet.loc[sheet["patient"].isin(validation), "video"].tolist(),
        test=sheet[sheet["patient"] == test].iloc[0],
    )
