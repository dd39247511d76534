"""Leave-one-patient-out folds from the video sheet."""

import pandas as pd

from endodepth.folds import development_patients, fold_videos

SHEET = pd.DataFrame(
    {
        "video": ["p1a", "p2a", "c1a", "p2b", "p3a", "c1b"],
        "patient": ["p1", "p2", "c1", "p2", "p3", "c1"],
    }
)


def test_test_patient_and_validation_subjects_are_held_out_of_training():
    fold = fold_videos(SHEET, "p2", ["c1"])
    assert fold.training == ["p1a", "p3a"]
    assert fold.validation == ["c1a", "c1b"]
    assert fold.test == ["p2a", "p2b"]


def test_every_video_is_in_exactly_one_part_of_each_fold():
    for patient in ["p1", "p2", "p3"]:
        fold = fold_videos(SHEET, patient, ["c1"])
        parts = fold.training + fold.validation + fold.test
        assert sorted(parts) == sorted(SHEET["video"])


def test_inference_only_videos_never_train_or_validate():
    sheet = SHEET.assign(role=["train"] * 6)
    sheet.loc[len(sheet)] = {"video": "p9a", "patient": "p9", "role": "inference"}
    sheet.loc[len(sheet)] = {"video": "c1c", "patient": "c1", "role": "inference"}
    sheet.loc[len(sheet)] = {"video": "p2c", "patient": "p2", "role": "inference"}
    for patient in ["p1", "p3"]:
        fold = fold_videos(sheet, patient, ["c1"])
        assert fold == fold_videos(SHEET, patient, ["c1"])  # adding them changes no fold
    assert fold_videos(sheet, "p2", ["c1"]).test == ["p2a", "p2b", "p2c"]  # tested in its fold
    assert fold_videos(sheet, "p9", ["c1"]).training == ["p1a", "p2a", "p2b", "p3a"]


def test_development_subjects_never_train_and_are_the_patients_defaults_are_chosen_on():
    sheet = SHEET.assign(role=["train"] * 6)
    sheet.loc[len(sheet)] = {"video": "d1a", "patient": "d1", "role": "development"}
    for patient in ["p1", "p2", "p3"]:
        assert fold_videos(sheet, patient, ["c1"]) == fold_videos(SHEET, patient, ["c1"])
    development = fold_videos(sheet, "d1", ["c1"])
    assert development.test == ["d1a"] and development.validation == ["c1a", "c1b"]
    assert development.training == ["p1a", "p2a", "p2b", "p3a"]
    assert development_patients(sheet, ["c1"]) == ["c1", "d1"]
    assert development_patients(SHEET, ["c1"]) == ["c1"]
