"""Folds of the leave-one-patient-out cross-validation (paper, "Experiment Setup").

A fold is named by its test patient (config ``folds.test``). Its test videos are that patient's,
its validation videos those of the validation subjects (config ``folds.validation``, the same in
every fold), its training videos all the others. A video of ``role`` ``inference`` or
``development`` (video sheet column; absent: ``train``) is never in a training or validation
set, so adding one retrains no fold; it is only tested, in the fold of its own patient if there
is one (a development subject's fold is a development fold, docs/protocol.md). Videos are ids of the video sheet
(``config/videos.tsv``, columns in ``workflow/schemas/videos.schema.yaml``), in sheet order.
Both the workflow (``workflow/rules/common.smk``) and the benchmarks (``bench/fold.py``) form
their folds here.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

__all__ = ["Fold", "development_patients", "fold_videos"]


@dataclass(frozen=True)
class Fold:
    """Video ids of one fold, each list in sheet order."""

    training: list[str]
    validation: list[str]
    test: list[str]


def fold_videos(sheet: pd.DataFrame, test_patient: str, validation_patients: list[str]) -> Fold:
    """The fold of ``test_patient``; ``sheet`` is the video sheet (columns ``video``,
    ``patient``, optionally ``role``).

    >>> sheet = pd.DataFrame({"video": ["a", "b", "c", "d"], "patient": ["p1", "p2", "p2", "c1"]})
    >>> fold_videos(sheet, "p2", ["c1"])
    Fold(training=['a'], validation=['d'], test=['b', 'c'])
    """
    patient = sheet["patient"]
    trained = sheet["role"] == "train" if "role" in sheet else pd.Series(True, sheet.index)
    held_out = patient.isin([test_patient, *validation_patients])
    return Fold(
        training=sheet.loc[~held_out & trained, "video"].tolist(),
        validation=sheet.loc[patient.isin(validation_patients) & trained, "video"].tolist(),
        test=sheet.loc[patient == test_patient, "video"].tolist(),
    )


def development_patients(sheet: pd.DataFrame, validation_patients: list[str]) -> list[str]:
    """Patients on which defaults may be chosen (docs/protocol.md): the validation subjects and
    the patients of ``role`` ``development`` videos, in sheet order.

    >>> sheet = pd.DataFrame({"video": ["a", "b", "c"], "patient": ["p1", "d1", "c1"],
    ...                       "role": ["train", "development", "train"]})
    >>> development_patients(sheet, ["c1"])
    ['d1', 'c1']
    """
    role = sheet["role"] if "role" in sheet else pd.Series("train", sheet.index)
    chosen = sheet["patient"].isin(validation_patients) | (role == "development")
    return list(dict.fromkeys(sheet.loc[chosen, "patient"]))
