"""SfM on the 35 real in-vivo sinus frames against the authors' SfM (issue 10).

The frames of ``../shared/data/real_sinus_dev`` (SOURCE.txt) are resized to 480 px wide to stay
fast (intrinsics by the pixel-centre rule); the default SfM options must register all of them in
one model whose camera path is within 2 % of the path length of the authors' after a similarity
fit, with enough points left by the default point filter. ``bench/sfm_real.py`` measures the
same on the full-size frames.
"""

import os
from pathlib import Path

import pytest

from endodepth.evaluation.sfm_reference import measure_sfm, read_reference, resize_frames

SHARED = Path(os.environ.get("ENDODEPTH_SHARED", Path(__file__).resolve().parents[2] / "shared"))
FOLDER = SHARED / "data" / "real_sinus_dev"
MIN_FILTERED_POINTS = 250
"""At 480 px the defaults (14 px parallax, 4.7 degrees on the 169-px camera of that size) left
304 points of 656 (the triangulation-angle filter binds; ``bench/sfm_real.py --width 480``,
2026-12-21, docs/training-data.md)."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not (FOLDER / "motion.yaml").is_file(), reason=f"{FOLDER} (the real frames) is not there"
    ),
]


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    reference = resize_frames(read_reference(FOLDER), 480, tmp_path_factory.mktemp("frames"))
    return measure_sfm(reference, threads=2)


def test_reference_is_read_as_its_source_describes():
    reference = read_reference(FOLDER)
    assert len(reference.image_names) == 35 and reference.centres.shape == (35, 3)
    assert reference.K[0, 0] == pytest.approx(677.171) and reference.K[1, 2] == 471.918


def test_all_real_frames_in_one_model_on_the_authors_path(measured):
    assert measured["models"] == 1
    assert measured["registered"] == measured["frames"] == 35
    assert measured["compared_frames"] == 35
    assert measured["path_error_percent"] < 2.0


def test_enough_points_survive_the_point_filter(measured):
    assert measured["filtered_points"] >= MIN_FILTERED_POINTS
