"""Visibility smoothing over registered frames, against a hand-made matrix and a naive loop."""

import numpy as np
import pandas as pd
import pytest

from endodepth.training_data.visibility import (
    VisibilityOptions,
    smooth_segment_visibility,
    smooth_visibility,
)


def table_of(matrix: np.ndarray) -> pd.DataFrame:
    frame_pos, point = np.nonzero(matrix)
    return pd.DataFrame({"frame_pos": frame_pos, "point": point})


def matrix_of(table: pd.DataFrame, shape: tuple[int, int]) -> np.ndarray:
    matrix = np.zeros(shape, dtype=bool)
    matrix[table["frame_pos"], table["point"]] = True
    return matrix


def test_hand_made_matrix_range_2():
    seen = np.zeros((8, 3), dtype=bool)
    seen[3, 0] = True  # visible in 1 .. 4
    seen[[0, 7], 1] = True  # visible in 0 .. 1 and 5 .. 7
    expected = np.zeros((8, 3), dtype=bool)
    expected[1:5, 0] = True
    expected[[0, 1, 5, 6, 7], 1] = True
    smoothed = smooth_visibility(table_of(seen), 8, VisibilityOptions(range=2))
    np.testing.assert_array_equal(matrix_of(smoothed, (8, 3)), expected)
    np.testing.assert_array_equal(matrix_of(smoothed[smoothed["observed"]], (8, 3)), seen)


def test_random_matrix_against_naive_loop():
    rng = np.random.default_rng(4)
    seen = rng.random((60, 40)) < 0.03
    for visibility_range in [1, 5, 30]:
        naive = np.zeros_like(seen)
        for j, n in zip(*np.nonzero(seen), strict=True):
            naive[max(j - visibility_range, 0) : j + visibility_range, n] = True
        smoothed = smooth_visibility(table_of(seen), 60, VisibilityOptions(range=visibility_range))
        np.testing.assert_array_equal(matrix_of(smoothed, seen.shape), naive)
        assert not smoothed.duplicated(["frame_pos", "point"]).any()


def test_range_zero_keeps_sfm_visibility_and_sorts():
    seen = np.random.default_rng(1).random((10, 7)) < 0.3
    smoothed = smooth_visibility(
        table_of(seen).sample(frac=1, random_state=0), 10, VisibilityOptions(range=0)
    )
    np.testing.assert_array_equal(matrix_of(smoothed, seen.shape), seen)
    assert smoothed["observed"].all()
    assert smoothed.equals(smoothed.sort_values(["frame_pos", "point"], ignore_index=True))


def test_frame_outside_the_registered_frames_is_an_error():
    with pytest.raises(ValueError, match=r"frame positions must lie in \[0, 5\)"):
        smooth_visibility(
            pd.DataFrame({"frame_pos": [5], "point": [0]}), 5, VisibilityOptions(range=3)
        )


def test_segment_visibility_stays_within_each_segment():
    seen = np.zeros((10, 2), dtype=bool)
    seen[4, 0] = True  # segment 0 (frames 0..4): spreads to 1..4 only
    seen[5, 1] = True  # segment 1 (frames 5..9): spreads to 5..7 only
    segment = np.repeat([0, 1], 5)
    smoothed = smooth_segment_visibility(table_of(seen), segment, VisibilityOptions(range=3))
    expected = np.zeros((10, 2), dtype=bool)
    expected[1:5, 0] = True
    expected[5:8, 1] = True
    np.testing.assert_array_equal(matrix_of(smoothed, (10, 2)), expected)
    alone = smooth_visibility(table_of(seen), 10, VisibilityOptions(range=3))
    assert matrix_of(alone, (10, 2))[5:, 0].any()  # without segments it would cross
