"""Test draws side by side: Table I and the comparisons of two or more studies, each on its own
set of test patients (a draw, docs/protocol.md), as the Markdown the README shows.

    python -m endodepth.evaluation.draws results/study results/study_fresh

reads each study's ``runs``, ``table_1`` and ``comparisons`` tables (written by the rule
``study``, :func:`endodepth.evaluation.study.read_table`) and prints, for each of
:data:`endodepth.evaluation.study.COMPARED`, every method's mean over folds with its 95 % t
interval and seed spread in each draw, then each comparison's estimate, interval and
Holm-adjusted p-value in each draw. Nothing is recomputed: the cells are the studies' own
numbers, rounded.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from endodepth.evaluation.report import _markdown
from endodepth.evaluation.study import (
    COMPARED,
    MISSING,
    SFM_REFERENCE,
    interval_cell,
    p_cell,
    read_table,
)

__all__ = ["comparisons_side_by_side", "draws_markdown", "table_1_side_by_side"]


def _number(value: float) -> str:
    return MISSING if pd.isna(value) else f"{value:.3f}"


def table_1_side_by_side(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """One row per (metric of :data:`COMPARED`, method) of any draw's Table I (``{draw: its
    table_1}``; the SfM reference row left out), with two columns per draw: the mean over
    folds with its interval, and ``<draw> seed sd``, the seed spread (a dash where a draw has
    no such method or one seed)."""
    methods = list(
        dict.fromkeys(m for t in tables.values() for m in t["method"] if m != SFM_REFERENCE)
    )
    rows = []
    for metric in COMPARED:
        for method in methods:
            row = {"metric": metric, "method": method}
            for draw, table in tables.items():
                found = table[table["method"] == method]
                if found.empty:
                    row |= {draw: MISSING, f"{draw} seed sd": MISSING}
                    continue
                r = found.iloc[0]
                row[draw] = interval_cell(r[metric], r[f"{metric}_low"], r[f"{metric}_high"])
                row[f"{draw} seed sd"] = _number(r[f"{metric}_seed_sd"])
            rows.append(row)
    return pd.DataFrame(rows)


def comparisons_side_by_side(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """One row per (a, b, metric) of any draw's comparisons (``{draw: its comparisons}``), with
    two columns per draw: the estimate of a - b with its interval, and ``<draw> p_holm``."""
    keys = list(
        dict.fromkeys(
            (a, b, metric)
            for t in tables.values()
            for a, b, metric in t[["a", "b", "metric"]].values
        )
    )
    rows = []
    for a, b, metric in keys:
        row = {"a": a, "b": b, "metric": metric}
        for draw, table in tables.items():
            found = table[(table["a"] == a) & (table["b"] == b) & (table["metric"] == metric)]
            if found.empty:
                row |= {draw: MISSING, f"{draw} p_holm": MISSING}
                continue
            r = found.iloc[0]
            row[draw] = interval_cell(r["estimate"], r["low"], r["high"])
            row[f"{draw} p_holm"] = p_cell(r["p_holm"])
        rows.append(row)
    return pd.DataFrame(rows)


def _draw_line(draw: str, runs: pd.DataFrame, comparisons: pd.DataFrame) -> str:
    methods = runs[runs["method"] != SFM_REFERENCE]
    tests = ", ".join(sorted(set(comparisons["test"])))
    return (
        f"- {draw}: {len(methods)} runs on the folds {', '.join(dict.fromkeys(methods['fold']))}"
        f"; comparisons: {tests or 'none'}"
    )


def draws_markdown(directories: list[Path]) -> str:
    """The Markdown of the draws in ``directories`` (each a study's ``results/<study.name>``,
    named by its folder): which runs each holds, Table I side by side
    (:func:`table_1_side_by_side`) and the comparisons side by side
    (:func:`comparisons_side_by_side`)."""
    draws = {Path(d).name: Path(d) for d in directories}
    if len(draws) != len(directories):
        raise ValueError(f"two of the studies {directories} share a folder name")
    runs = {name: read_table(d, "runs") for name, d in draws.items()}
    tables = {name: read_table(d, "table_1") for name, d in draws.items()}
    comparisons = {name: read_table(d, "comparisons") for name, d in draws.items()}
    return (
        "\n\n".join(
            [
                "## Table I of each draw: mean over folds [95 % t interval]; seed sd: spread over "
                "seeds within a fold",
                "\n".join(_draw_line(d, runs[d], comparisons[d]) for d in draws),
                _markdown(table_1_side_by_side(tables)),
                "## Comparisons of each draw: a - b [95 % interval], Holm-adjusted p within the draw",
                _markdown(comparisons_side_by_side(comparisons)),
            ]
        )
        + "\n"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("studies", nargs="+", type=Path, help="results/<study.name> folders")
    print(draws_markdown(parser.parse_args(argv).studies), end="")


if __name__ == "__main__":
    main()
