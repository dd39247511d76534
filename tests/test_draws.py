"""Test draws side by side (endodepth.evaluation.draws): the cells are each study's own Table I
and comparisons, checked against a t interval computed here with scipy."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from endodepth.evaluation.draws import (
    comparisons_side_by_side,
    draws_markdown,
    main,
    table_1_side_by_side,
)
from endodepth.evaluation.study import (
    METRICS,
    comparisons_table,
    read_table,
    table_1,
    write_table,
)

FOLDS = ("fold_A", "fold_B", "fold_C")


def runs(shift: float, methods: tuple[str, ...]) -> pd.DataFrame:
    """A study's runs table: three folds, three seeds of each method; method i scores
    0.1 * (i + 1) + shift plus a fold and a seed term on every metric."""
    rows = []
    for i, method in enumerate(methods):
        for f, fold in enumerate(FOLDS):
            for seed in range(3):
                score = 0.1 * (i + 1) + shift + 0.01 * f**2 + 0.002 * seed * (i + 1)
                rows.append(
                    {"fold": fold, "method": method, "seed": seed} | dict.fromkeys(METRICS, score)
                )
    return pd.DataFrame(rows)


def write_study(directory, table: pd.DataFrame) -> None:
    directory.mkdir()
    write_table(table, directory / "runs.csv")
    write_table(table_1(table), directory / "table_1.csv")
    write_table(comparisons_table(table, [("a", "b")]), directory / "comparisons.csv")


@pytest.fixture
def two_draws(tmp_path):
    """Draw "first" with methods a, b; draw "fresh" with a, b, c, 0.05 worse."""
    first, fresh = tmp_path / "first", tmp_path / "fresh"
    write_study(first, runs(0.0, ("a", "b")))
    write_study(fresh, runs(0.05, ("a", "b", "c")))
    return first, fresh


def t_cell(values: np.ndarray) -> str:
    mean = values.mean()
    half = stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return f"{mean:.3f} [{mean - half:.3f}, {mean + half:.3f}]"


def test_table_1_cells_are_the_fold_means_with_their_t_interval(two_draws):
    first, fresh = two_draws
    tables = {d.name: read_table(d, "table_1") for d in two_draws}
    side = table_1_side_by_side(tables).set_index(["metric", "method"])
    for draw, shift in (("first", 0.0), ("fresh", 0.05)):
        table = runs(shift, ("a", "b"))
        folds = table[table["method"] == "b"].groupby("fold")["sfm_abs_rel"].mean().to_numpy()
        assert side.loc[("sfm_abs_rel", "b"), draw] == t_cell(folds)
        seed_sd = table[table["method"] == "b"].groupby("fold")["sfm_abs_rel"].std().mean()
        assert side.loc[("sfm_abs_rel", "b"), f"{draw} seed sd"] == f"{seed_sd:.3f}"
    # c is only in the fresh draw
    assert side.loc[("ct_residual_mm", "c"), "first"] == "–"
    assert side.loc[("ct_residual_mm", "c"), "fresh"] != "–"


def test_comparisons_cells_are_each_draws_estimate_interval_and_holm_p(two_draws):
    tables = {d.name: read_table(d, "comparisons") for d in two_draws}
    side = comparisons_side_by_side(tables).set_index(["a", "b", "metric"])
    for draw, table in tables.items():
        row = table[table["metric"] == "dense_truth_abs_rel"].iloc[0]
        cell = side.loc[("a", "b", "dense_truth_abs_rel"), draw]
        assert cell == f"{row['estimate']:.3f} [{row['low']:.3f}, {row['high']:.3f}]"
        assert (
            side.loc[("a", "b", "dense_truth_abs_rel"), f"{draw} p_holm"] == f"{row['p_holm']:.2g}"
        )
    # a is 0.1 better than b on every run, with seed terms that make the differences vary
    assert side.loc[("a", "b", "sfm_abs_rel"), "first"].startswith("-0.10")


def test_markdown_names_each_draws_runs_and_folds(two_draws, capsys):
    main([str(d) for d in two_draws])
    text = capsys.readouterr().out
    assert "- first: 18 runs on the folds fold_A, fold_B, fold_C" in text
    assert "- fresh: 27 runs on the folds fold_A, fold_B, fold_C" in text
    assert "| metric | method | first | first seed sd | fresh | fresh seed sd |" in text
    assert text == draws_markdown(list(two_draws))


def test_a_draw_without_its_study_is_named(two_draws, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing/runs\.csv: no such study table"):
        draws_markdown([two_draws[0], tmp_path / "missing"])
