"""The study across folds, methods and seeds (paper, "Cross-patient Study", "Comparison Study"
and "Ablation Study"): Table I, the comparisons, the cross-patient table, Fig. 4a, Fig. 4b and
the qualitative Fig. 3.

Input: the per-frame tables of every run (fold, method, seed: ``eval_per_frame.parquet``,
columns ``fold, method, seed`` then :data:`endodepth.evaluation.fold.FRAME_COLUMNS`)
concatenated into one table. The training run is the unit (docs/protocol.md): a run's score is
the mean of its per-frame values over all its test frames (:func:`run_table`), a fold's score
the mean of its runs' (seeds, :func:`fold_table`), and Table I gives each method's mean over
folds with a t interval over folds (:func:`table_1`), so that every fold weighs the same
whatever its number of frames. The study's claims are compared at the level of runs and
corrected together with Holm (:func:`comparisons_table`). Per-frame values are detail (the box
plots); they are never tested. A fold without CT or dense-truth rows gets NaN there.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import trimesh  # noqa: E402

from endodepth.evaluation.fold import FRAME_COLUMNS  # noqa: E402
from endodepth.evaluation.fusion import fused_models_wide, read_fold_fusions  # noqa: E402
from endodepth.evaluation.prediction import load_predictions  # noqa: E402
from endodepth.evaluation.report import (  # noqa: E402
    QualitativeFiles,
    QualitativeRow,
    _markdown,
    ct_scale,
    residual_boxplot,
    surface_near,
)
from endodepth.evaluation.statistics import holm, paired_t, signed_rank, t_interval  # noqa: E402
from endodepth.training_data.sparse_video import load_sparse_video  # noqa: E402

__all__ = [
    "COMPARED",
    "METRICS",
    "PAPER_METHOD",
    "SFM_REFERENCE",
    "comparisons_table",
    "cross_patient_table",
    "ct_per_method_boxplot",
    "fold_table",
    "fused_models_table",
    "interval_cell",
    "methods_per_fold_figure",
    "methods_per_fold_table",
    "p_cell",
    "qualitative_frames",
    "qualitative_rows",
    "qualitative_study_figure",
    "read_per_frame",
    "read_table",
    "registered_cloud",
    "run_table",
    "runs_figure",
    "study_markdown",
    "table_1",
    "write_table",
]

PAPER_METHOD = "sfl+dcl"
SFM_REFERENCE = "sfm"
"""Table I's reference row: the sparse SfM depth itself, scored only at its own points."""
CT_SCALING = "similarity"
RUN_KEYS = ["fold", "method", "seed"]
METRICS: dict[str, tuple[str, str | None, str]] = {
    "sfm_abs_rel": ("sfm", None, "abs_rel"),
    "sfm_delta_1.25": ("sfm", None, "delta_1.25"),
    "sfm_delta_1.5625": ("sfm", None, "delta_1.5625"),
    "sfm_delta_1.953125": ("sfm", None, "delta_1.953125"),
    "dense_truth_abs_rel": ("dense_truth", None, "abs_rel"),
    "dense_truth_delta_1.25": ("dense_truth", None, "delta_1.25"),
    "sparse_truth_abs_rel": ("sparse_truth", None, "abs_rel"),
    "sparse_truth_delta_1.25": ("sparse_truth", None, "delta_1.25"),
    "ct_residual_mm": ("ct", CT_SCALING, "residual_mm"),
    "ct_tre_mm": ("ct", CT_SCALING, "tre_mm"),
}
"""A run's scores: column -> (evaluation, scaling, metric) of the per-frame rows it averages;
scaling None is the study's (``study.scaling``)."""
COMPARED = ("sfm_abs_rel", "dense_truth_abs_rel", "ct_residual_mm")
"""The scores the study's comparisons test (the paper's Table I, walls and CT)."""
COMPARISON_COLUMNS = ["a", "b", "metric", "test", "n", "estimate", "low", "high", "p_value"]
FUSION_METRICS = (
    "accuracy_mean_mm",
    "accuracy_p95_mm",
    "completeness",
    "true_accuracy_mean_mm",
    "true_completeness",
    "tre_mm",
)
SFM_ONLY_MODEL = "sfm_reference"
"""The fused-model table's reference: the SfM-only mesh of the same video."""
MISSING = "–"


def write_table(table: pd.DataFrame, path: str | Path) -> None:
    """One of the study's tables (runs, table_1, comparisons, ...) as CSV: a header of its
    columns, a line per row, no index; :func:`read_table` reads it back."""
    table.to_csv(path, index=False)


def read_table(directory: str | Path, name: str) -> pd.DataFrame:
    """The study table ``name`` (``runs``, ``table_1``, ``comparisons``, ...) of the study
    written to ``directory`` (``results/<study.name>``) by :func:`write_table`.

    A missing table is an error that names it and the command that writes it."""
    path = Path(directory) / f"{name}.csv"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no such study table; the study writes it: snakemake --cores 2 study, "
            f"with the --configfile whose study.name is {Path(directory).name}"
        )
    return pd.read_csv(path)


def read_per_frame(path: str | Path, fold: str, method: str, seed: int = 0) -> pd.DataFrame:
    """The per-frame table of one run (fold, method, seed), with its ``fold``, ``method`` and
    ``seed`` columns.

    A table that names another fold, method or seed is an error (a wrong path in the rule)."""
    table = pd.read_parquet(path)
    for column, value in (("fold", fold), ("method", method), ("seed", seed)):
        if column in table and len(table) and set(table[column]) != {value}:
            raise ValueError(
                f"{path}: column {column} holds {sorted(set(table[column]))}, expected {value}"
            )
    labelled = table[FRAME_COLUMNS].assign(fold=fold, method=method, seed=seed)
    return labelled[[*RUN_KEYS, *FRAME_COLUMNS]]


def run_table(per_frame: pd.DataFrame, scaling: str = "depth_scaling") -> pd.DataFrame:
    """One row per run (``fold, method, seed``, in order of appearance): the mean over the run's
    frames of each of :data:`METRICS` (``scaling``: how the predictions were scaled for the
    SfM, dense-truth and sparse-truth errors), NaN where the run has no such rows."""
    runs = per_frame[RUN_KEYS].drop_duplicates().reset_index(drop=True)
    keyed = per_frame.set_index(["evaluation", "scaling", "metric"]).sort_index()
    for column, (evaluation, metric_scaling, metric) in METRICS.items():
        key = (evaluation, metric_scaling or scaling, metric)
        rows = keyed.loc[[key]] if key in keyed.index else keyed.iloc[:0]
        means = rows.groupby(RUN_KEYS)["value"].mean()
        runs[column] = means.reindex(pd.MultiIndex.from_frame(runs[RUN_KEYS])).to_numpy()
    return runs


def fold_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (fold, method): the mean over its seeds of each metric, ``seeds`` and, for
    :data:`COMPARED`, ``<metric>_seed_sd``, the standard deviation over its seeds (NaN for one
    seed): how far a run moves from seed to seed."""
    grouped = runs.groupby(["fold", "method"], sort=False)
    folds = grouped[list(METRICS)].mean()
    folds.insert(0, "seeds", grouped.size())
    for column in COMPARED:
        folds[f"{column}_seed_sd"] = grouped[column].std()
    return folds.reset_index()


def table_1(runs: pd.DataFrame, level: float = 0.95) -> pd.DataFrame:
    """Paper Table I (evaluation against SfM) with the dense-truth, sparse-truth and CT scores.

    One row per method (in order of appearance): for each of :data:`METRICS` the mean over
    folds of the fold's score (:func:`fold_table`) with ``<metric>_low``, ``<metric>_high``,
    its ``level`` t interval over folds, and ``<metric>_folds``, the folds with a value; for
    :data:`COMPARED` also ``<metric>_seed_sd``, the mean over folds of the seed standard
    deviation (NaN with one seed), beside which a difference between methods is read;
    ``seeds``: the most seeds of a fold. The :data:`SFM_REFERENCE` row has sparse-truth values
    only.
    """
    folds = fold_table(runs)
    rows = []
    for method, group in folds.groupby("method", sort=False):
        row: dict[str, object] = {"method": method, "seeds": int(group["seeds"].max())}
        for column in METRICS:
            values = group[column].dropna().to_numpy()
            mean, low, high = t_interval(values, level)
            row |= {column: mean, f"{column}_low": low, f"{column}_high": high}
            row[f"{column}_folds"] = len(values)
        for column in COMPARED:
            row[f"{column}_seed_sd"] = group[f"{column}_seed_sd"].mean()
        rows.append(row)
    return pd.DataFrame(rows)


def comparisons_table(
    runs: pd.DataFrame, pairs: list[tuple[str, str]], level: float = 0.95
) -> pd.DataFrame:
    """The study's claims: each pair ``(a, b)`` of ``pairs`` on each of :data:`COMPARED`, one
    family whose p-values are adjusted together with Holm (``p_holm``).

    Where both methods have the same two or more seeds in every fold, the runs are paired by
    (fold, seed) and the differences a - b tested with the Wilcoxon signed-rank test, with
    the Hodges-Lehmann estimate and interval (:func:`endodepth.evaluation.statistics.signed_rank`);
    otherwise the seed means of each fold are paired and tested with a paired t-test, with the
    t interval of the mean difference (:func:`endodepth.evaluation.statistics.paired_t`). Each
    row: ``a, b, metric, test, n`` (pairs), ``estimate, low, high`` (of the tested quantity),
    ``p_value, p_holm``, and ``seed_sd_a``, ``seed_sd_b`` (:func:`table_1`'s seed spread).
    """
    folds = fold_table(runs)
    rows = []
    for a, b in pairs:
        by_seed = _seeded_pairs(runs, a, b)
        for column in COMPARED:
            if by_seed is not None:
                differences = (by_seed[f"{column}_a"] - by_seed[f"{column}_b"]).dropna()
                test = signed_rank(differences.to_numpy(), level)
            else:
                wide = folds.pivot(index="fold", columns="method", values=column)
                differences = (wide[a] - wide[b]).dropna()
                test = paired_t(differences.to_numpy(), level)
            spread = folds.groupby("method")[f"{column}_seed_sd"].mean()
            rows.append(
                {"a": a, "b": b, "metric": column}
                | asdict(test)
                | {"seed_sd_a": spread.get(a, np.nan), "seed_sd_b": spread.get(b, np.nan)}
            )
    table = pd.DataFrame(rows, columns=[*COMPARISON_COLUMNS, "seed_sd_a", "seed_sd_b"])
    table.insert(table.columns.get_loc("p_value") + 1, "p_holm", holm(table["p_value"]))
    return table


def _seeded_pairs(runs: pd.DataFrame, a: str, b: str) -> pd.DataFrame | None:
    """The runs of ``a`` and ``b`` joined on (fold, seed), or None unless both have the same
    two or more seeds in every fold."""
    first = runs[runs["method"] == a].set_index(["fold", "seed"])[list(COMPARED)]
    second = runs[runs["method"] == b].set_index(["fold", "seed"])[list(COMPARED)]
    seeds = first.groupby(level="fold").size()
    if set(first.index) != set(second.index) or first.empty or seeds.min() < 2:
        return None
    return first.add_suffix("_a").join(second.add_suffix("_b")).reset_index()


def cross_patient_table(
    runs: pd.DataFrame,
    method: str = PAPER_METHOD,
    max_abs_rel: float = 0.15,
    min_delta: float = 0.80,
    level: float = 0.95,
) -> pd.DataFrame:
    """The paper's Cross-patient Study for one method: one row per fold (test patient), the
    fold's scores (seed means, :func:`fold_table`) of SfM abs_rel and delta_1.25, dense-truth
    abs_rel, the CT residual and TRE (mm), its ``seeds``, and the bars ``sfm_abs_rel_ok``
    (abs_rel <= ``max_abs_rel``) and ``sfm_delta_1.25_ok`` (delta_1.25 >= ``min_delta``). Then
    the rows ``mean``, ``low``, ``high`` (its ``level`` t interval over folds), ``min`` and
    ``max`` of the score columns (seeds and bars left empty there).
    """
    scores = ["sfm_abs_rel", "sfm_delta_1.25", "dense_truth_abs_rel", "ct_residual_mm", "ct_tre_mm"]
    folds = fold_table(runs)
    folds = folds[folds["method"] == method].set_index("fold")[["seeds", *scores]]
    folds["seeds"] = folds["seeds"].astype("Int64")
    for column, passed in [
        ("sfm_abs_rel_ok", folds["sfm_abs_rel"] <= max_abs_rel),
        ("sfm_delta_1.25_ok", folds["sfm_delta_1.25"] >= min_delta),
    ]:
        score = column.removesuffix("_ok")
        folds[column] = passed.astype("boolean").mask(folds[score].isna())
    intervals = {column: t_interval(folds[column].dropna().to_numpy(), level) for column in scores}
    summary = pd.DataFrame(
        {
            "mean": {c: intervals[c][0] for c in scores},
            "low": {c: intervals[c][1] for c in scores},
            "high": {c: intervals[c][2] for c in scores},
            "min": folds[scores].min(),
            "max": folds[scores].max(),
        }
    ).T
    table = pd.concat([folds.rename_axis("fold"), summary.rename_axis("fold")])
    return table.reset_index()[["fold", *folds.columns]]


def _rows(per_frame: pd.DataFrame, evaluation: str, scaling: str, metric: str) -> pd.DataFrame:
    return per_frame[
        (per_frame["evaluation"] == evaluation)
        & (per_frame["scaling"] == scaling)
        & (per_frame["metric"] == metric)
    ]


def fused_models_table(
    fusions: list[Path], max_accuracy_mm: float = 1.0, min_completeness: float = 0.80
) -> pd.DataFrame:
    """The fused 3D models across folds (issue 14; docs/evaluation.md, section 7).

    ``fusions``: the ``fusion.csv`` of each fold (columns ``fold, video, model, metric,
    value``). One row per (fold, video, model) with :data:`FUSION_METRICS`, the video's
    ``depth_scaling_scale_cv`` (spread of the per-frame Depth Scaling factors: the scale drift
    that a global scale cannot follow) and the bars ``accuracy_ok`` (mean accuracy <=
    ``max_accuracy_mm``), ``completeness_ok`` (>= ``min_completeness``) and
    ``completeness_above_sfm`` (above the :data:`SFM_ONLY_MODEL` mesh of the same video; empty
    on that mesh's own row). Then per model the rows ``mean`` and ``std`` across the rows of
    that model (bars left empty there).
    """
    columns = ["fold", "video", "model", *FUSION_METRICS, "depth_scaling_scale_cv"]
    bars = ["accuracy_ok", "completeness_ok", "completeness_above_sfm"]
    if not fusions:
        return pd.DataFrame(columns=[*columns, *bars])
    long = read_fold_fusions(fusions)
    video = long[long["model"] == "video"]
    drift = video[video["metric"] == "depth_scaling_scale_cv"].set_index(["fold", "video"])
    wide = fused_models_wide(long, list(FUSION_METRICS)).reindex(columns=list(FUSION_METRICS))
    wide = wide.reset_index().join(
        drift["value"].rename("depth_scaling_scale_cv"), on=["fold", "video"]
    )
    reference = wide[wide["model"] == SFM_ONLY_MODEL].set_index(["fold", "video"])["completeness"]
    sfm_completeness = wide.join(reference.rename("sfm"), on=["fold", "video"])["sfm"]
    fused = wide["model"] != SFM_ONLY_MODEL
    wide["accuracy_ok"] = (wide["accuracy_mean_mm"] <= max_accuracy_mm).astype("boolean")
    wide["completeness_ok"] = (wide["completeness"] >= min_completeness).astype("boolean")
    wide["completeness_above_sfm"] = (wide["completeness"] > sfm_completeness).astype("boolean")
    wide.loc[~fused, "completeness_above_sfm"] = pd.NA
    scores = [*FUSION_METRICS, "depth_scaling_scale_cv"]
    summary = wide.groupby("model", sort=False)[scores].agg(["mean", "std"])
    summary_rows = [
        {"fold": statistic, "video": "", "model": model}
        | {c: summary.loc[model, (c, statistic)] for c in scores}
        for statistic in ("mean", "std")
        for model in summary.index
    ]
    return pd.concat([wide, pd.DataFrame(summary_rows)], ignore_index=True)[[*columns, *bars]]


def methods_per_fold_table(runs: pd.DataFrame, method: str = PAPER_METHOD) -> pd.DataFrame:
    """Every method on every fold: the comparison of Table I before the mean over folds.

    One row per (fold, method), folds in order: the fold's scores (seed means) of SfM abs_rel
    and delta_1.25, dense-truth abs_rel and the CT residual (mm), ``seeds``, the seed spread
    of SfM abs_rel (``sfm_abs_rel_seed_sd``), and ``sfm_abs_rel_ratio``, ``method``'s SfM
    abs_rel over the row's (at most 0.5 where ``method`` has half the error or less).
    """
    columns = ["seeds", "sfm_abs_rel", "sfm_abs_rel_seed_sd", "sfm_delta_1.25"]
    columns += ["dense_truth_abs_rel", "ct_residual_mm"]
    folds = fold_table(runs)
    order = {fold: i for i, fold in enumerate(dict.fromkeys(folds["fold"]))}
    folds = folds.sort_values("fold", key=lambda f: f.map(order), kind="stable")
    reference = folds[folds["method"] == method].set_index("fold")["sfm_abs_rel"]
    folds["sfm_abs_rel_ratio"] = folds["fold"].map(reference).to_numpy() / folds["sfm_abs_rel"]
    return folds[["fold", "method", *columns, "sfm_abs_rel_ratio"]].reset_index(drop=True)


def methods_per_fold_figure(per_fold: pd.DataFrame, path: Path, max_abs_rel: float = 0.15) -> None:
    """Grouped bars of :func:`methods_per_fold_table`: each fold's SfM-based abs_rel (left,
    with the seed standard deviation as an error bar) and CT residual (right, mm) per method,
    with the cross-patient bar ``max_abs_rel``."""
    folds = list(dict.fromkeys(per_fold["fold"]))
    methods = list(dict.fromkeys(per_fold["method"]))
    table = per_fold.set_index(["fold", "method"])
    width = 0.8 / len(methods)
    figure, axes = plt.subplots(1, 2, figsize=(5 + 1.6 * len(folds), 4))
    for axis, column, spread, title in (
        (axes[0], "sfm_abs_rel", "sfm_abs_rel_seed_sd", "SfM-based abs rel (bar: seed sd)"),
        (axes[1], "ct_residual_mm", None, "CT residual (mm)"),
    ):
        for i, method in enumerate(methods):
            values = [table[column].get((fold, method), np.nan) for fold in folds]
            errors = (
                [table[spread].get((fold, method), np.nan) for fold in folds] if spread else None
            )
            axis.bar(
                np.arange(len(folds)) + (i - (len(methods) - 1) / 2) * width,
                values,
                width,
                yerr=errors,
                label=method,
            )
        axis.set_xticks(np.arange(len(folds)), [f.removeprefix("fold_") for f in folds])
        axis.set_title(title)
        axis.set_xlabel("test patient")
    axes[0].axhline(
        max_abs_rel, color="black", linestyle="--", linewidth=1, label=f"bar {max_abs_rel}"
    )
    axes[0].legend(fontsize=8)
    figure.suptitle("Every method on every fold, mean of its seeds (methods_per_fold.csv)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def runs_figure(runs: pd.DataFrame, table: pd.DataFrame, path: Path) -> None:
    """Every run of the study, the unit of its statistics: for each of :data:`COMPARED`, one dot
    per run (fold and seed) of each method, coloured by fold, beside the method's mean over
    folds with its t interval (:func:`table_1`)."""
    methods = list(dict.fromkeys(runs["method"]))
    folds = list(dict.fromkeys(runs["fold"]))
    colours = plt.get_cmap("tab10")
    figure, axes = plt.subplots(1, len(COMPARED), figsize=(4.2 * len(COMPARED), 4))
    intervals = table.set_index("method")
    for axis, column in zip(axes, COMPARED, strict=True):
        for i, method in enumerate(methods):
            for f, fold in enumerate(folds):
                values = runs.loc[(runs["method"] == method) & (runs["fold"] == fold), column]
                offsets = i - 0.25 + 0.5 * (f + 0.5) / len(folds) + np.zeros(len(values))
                label = fold.removeprefix("fold_") if i == 0 else None
                axis.scatter(offsets, values, s=14, color=colours(f % 10), label=label, zorder=3)
            if method in intervals.index and pd.notna(intervals.loc[method, column]):
                mean = intervals.loc[method, column]
                low, high = (
                    intervals.loc[method, f"{column}_low"],
                    intervals.loc[method, f"{column}_high"],
                )
                axis.errorbar(
                    i + 0.33,
                    mean,
                    yerr=[[mean - low], [high - mean]] if pd.notna(low) else None,
                    fmt="D",
                    color="black",
                    capsize=4,
                    zorder=4,
                )
        axis.set_xticks(range(len(methods)), methods, rotation=20, fontsize=8)
        axis.set_title(column)
    axes[0].legend(title="test patient", fontsize=7)
    figure.suptitle("Every run (dots: fold and seed; diamond: mean over folds, 95 % t interval)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def ct_per_method_boxplot(
    per_frame: pd.DataFrame, fold: str, methods: list[str], path: Path
) -> None:
    """Paper Fig. 4b: box plots of the per-frame CT residual (mm) of each method on one fold,
    seed 0 (detail: the frames are not tested, :func:`comparisons_table` tests the runs).
    Methods without CT rows there get no box."""
    residuals = _rows(per_frame, "ct", CT_SCALING, "residual_mm")
    residuals = residuals[(residuals["fold"] == fold) & (residuals["seed"] == 0)]
    labels, values = [], []
    for method in methods:
        method_values = residuals.loc[residuals["method"] == method, "value"].to_numpy()
        if len(method_values):
            labels.append(f"{method}\nmedian {np.median(method_values):.3f}")
            values.append(method_values)
    patient = fold.removeprefix("fold_")
    xlabel = f"method, test patient {patient}, seed 0 (per-frame detail)"
    residual_boxplot(values, labels, xlabel, "CT-based evaluation per method", path, 1.6)


def registered_cloud(path: str | Path, frame: int) -> np.ndarray:
    """The ``registered (N, 3)`` cloud (CT mm) of ``frame`` in a file of
    :func:`endodepth.evaluation.ct.write_registered_clouds`."""
    with np.load(path) as clouds:
        return clouds["registered"][int(np.flatnonzero(clouds["frame"] == frame)[0])]


def qualitative_frames(
    files: list[QualitativeFiles], frames: np.ndarray, count: int = 3
) -> list[int]:
    """The frames of paper Fig. 3: ``count`` frames spread evenly over the CT frames that every
    method's ``ct_clouds`` holds, or over the registered ``frames: (N,)`` of the video where
    some method has no CT clouds (a video without CT)."""
    if all(f.ct_clouds is not None for f in files):
        for f in files:
            with np.load(f.ct_clouds) as clouds:
                frames = np.intersect1d(frames, clouds["frame"])
    if not len(frames):
        return []
    picks = np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round())
    return [int(frames[int(i)]) for i in picks]


def qualitative_rows(
    video_name: str, files: dict[str, QualitativeFiles], count: int = 3
) -> list[dict[str, QualitativeRow]]:
    """Paper Fig. 3's data: per frame of :func:`qualitative_frames`, one
    :class:`QualitativeRow` per method. A CT frame's prediction is scaled by that method's
    IMLOP scale (mm) and carries its registered cloud and the CT vertices around all the
    row's clouds; otherwise the prediction keeps its own scale."""
    video = load_sparse_video(next(iter(files.values())).sparse)
    frames = qualitative_frames(list(files.values()), video.frame_index, count)
    with_ct = all(f.ct_clouds is not None for f in files.values())
    vertices = None
    if with_ct:
        vertices = np.asarray(trimesh.load_mesh(next(iter(files.values())).ct_surface).vertices)
    predictions = {m: load_predictions(f.predictions) for m, f in files.items()}
    tables = {m: pd.read_parquet(f.per_frame) for m, f in files.items()}
    rows = []
    for frame in frames:
        j = int(np.flatnonzero(video.frame_index == frame)[0])
        clouds = {m: registered_cloud(f.ct_clouds, frame) for m, f in files.items() if with_ct}
        surface = surface_near(vertices, np.vstack(list(clouds.values()))) if with_ct else None
        row = {}
        for method, prediction in predictions.items():
            scale = ct_scale(tables[method], frame) if with_ct else float(prediction["scale"][j])
            row[method] = QualitativeRow(
                title=f"{video_name} frame {frame}",
                image=video.images[j],
                depth=scale * prediction["depth"][j],
                true_depth=None,
                mask=video.mask,
                registered=clouds.get(method),
                surface=surface,
            )
        rows.append(row)
    return rows


def qualitative_study_figure(rows: list[dict[str, QualitativeRow]], path: Path) -> None:
    """Paper Fig. 3 (and the overlays of its Fig. 5): one row per frame: the frame, each
    method's predicted depth (one colour range per row, as the paper normalises the methods
    with the same max depth), then each method's registered cloud (red) on the CT (grey)."""
    methods = list(rows[0]) if rows else []
    with_ct = bool(rows) and all(r.registered is not None for r in rows[0].values())
    columns = 1 + len(methods) * (2 if with_ct else 1)
    figure = plt.figure(figsize=(2.6 * columns, 2.4 * max(len(rows), 1)))
    for i, row in enumerate(rows):
        first = row[methods[0]]
        axis = figure.add_subplot(len(rows), columns, i * columns + 1)
        axis.imshow(first.image)
        axis.set_title(first.title, fontsize=8)
        axis.set_axis_off()
        top = max(np.percentile(r.depth[r.mask], 98) for r in row.values())
        unit = " (mm)" if with_ct else ""
        for k, (method, entry) in enumerate(row.items()):
            axis = figure.add_subplot(len(rows), columns, i * columns + 2 + k)
            shown = axis.imshow(
                np.where(entry.mask, entry.depth, np.nan), cmap="turbo", vmin=0, vmax=top
            )
            axis.set_title(f"{method}: depth{unit}", fontsize=8)
            axis.set_axis_off()
            if with_ct:
                cloud = figure.add_subplot(
                    len(rows), columns, i * columns + 2 + len(methods) + k, projection="3d"
                )
                cloud.scatter(*entry.surface.T, s=0.2, c="0.6", alpha=0.3)
                cloud.scatter(*entry.registered.T, s=0.5, c="tab:red")
                both = np.vstack([entry.surface, entry.registered])
                cloud.set_box_aspect(np.ptp(both, axis=0) + 1e-6)
                cloud.set_title(f"{method}: on CT", fontsize=8)
                cloud.set_axis_off()
        figure.colorbar(shown, ax=axis, fraction=0.04)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _cells(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` for :func:`_markdown`: missing values as a dash."""
    return table.astype(object).where(table.notna(), MISSING)


def interval_cell(mean: float, low: float, high: float) -> str:
    """A score as the Markdown shows it: "mean [low, high]", the interval left out where there
    is none, a dash without a score."""
    if pd.isna(mean):
        return MISSING
    return f"{mean:.3f}" if pd.isna(low) else f"{mean:.3f} [{low:.3f}, {high:.3f}]"


def p_cell(p: float) -> str:
    """A p-value as the Markdown shows it: two significant digits, a dash without one."""
    return MISSING if pd.isna(p) else f"{p:.2g}"


def _with_intervals(table: pd.DataFrame) -> pd.DataFrame:
    """Table I for the Markdown: each score ``X`` with its ``X_low``, ``X_high`` as one cell
    (:func:`interval_cell`); counts dropped."""
    shown = table[["method", "seeds", *METRICS]].copy()
    for column in METRICS:
        shown[column] = [
            interval_cell(m, lo, hi)
            for m, lo, hi in zip(
                table[column], table[f"{column}_low"], table[f"{column}_high"], strict=True
            )
        ]
    return shown


def _fused_section(fused: pd.DataFrame | None, method: str) -> list[str]:
    """The study.md section of the fused models (none without a table, a line when empty)."""
    if fused is None:
        return []
    title = f"## Fused 3D models (fusion.csv): {method}, every fold's test videos with CT"
    if fused.empty:
        return [title, "No fold of the study has a test video with CT."]
    videos = fused[fused["video"] != ""][["fold", "video"]].drop_duplicates()
    links = ", ".join(
        f"[{fold}, {video}](../{fold}/fusion/{video}/figure.png)"
        for fold, video in videos.itertuples(index=False)
    )
    return [
        title,
        "Accuracy: distance of the model's vertices to CT after IMLOP (mm); completeness: share "
        "of the viewed CT surface within 1 mm; `true_*` at the true pose; "
        "`depth_scaling_scale_cv`: spread of the per-frame scales (docs/evaluation.md, "
        "section 7). Figures: " + links + ".",
        _markdown(_cells(fused)),
    ]


def study_markdown(
    table: pd.DataFrame,
    comparisons: pd.DataFrame,
    cross_patient: pd.DataFrame,
    per_fold: pd.DataFrame,
    figures: dict[str, str],
    method: str = PAPER_METHOD,
    scaling: str = "depth_scaling",
    fused: pd.DataFrame | None = None,
    fused_method: str = PAPER_METHOD,
) -> str:
    """The text of the study's ``study.md``: Table I with intervals over folds, the
    comparisons (the study's claims, Holm-adjusted), the cross-patient table, every method on
    every fold, the fused models (:func:`fused_models_table`, with a link to each video's
    ``figure.png``) and links to the figures (``{title: file name}``). ``fused_method``: the
    method the fused models come from."""
    shown = comparisons.assign(
        p_value=[p_cell(p) for p in comparisons["p_value"]],
        p_holm=[p_cell(p) for p in comparisons["p_holm"]],
    )
    parts = [
        "# Study across folds, methods and seeds",
        "Made by the `study` rule from the `eval_per_frame.parquet` of every run; the same "
        "numbers are in the CSV files beside this one (runs.csv: every run's scores). A run "
        "(fold, method, seed) is the unit: its frames are averaged first, a fold's score is "
        "the mean of its seeds', and intervals are over folds (docs/protocol.md).",
        f"## Table I (table_1.csv): mean over folds [95 % t interval], scaling: {scaling}",
        "`sparse_truth`: the true depth at the SfM points only; the row `sfm` is the sparse SfM "
        "depth itself, which only those columns can score. The seed spread (`*_seed_sd`, "
        "the standard deviation over seeds within a fold) is in table_1.csv.",
        _markdown(_cells(_with_intervals(table))),
        "## Comparisons (comparisons.csv): the study's claims, one family, Holm-adjusted",
        "estimate = a - b: the Hodges-Lehmann estimate over (fold, seed) pairs with a Wilcoxon "
        "signed-rank test, or the mean over folds with a paired t-test; [low, high] its 95 % "
        "interval; seed_sd: the seed spread of each method, beside which a difference is read.",
        _markdown(_cells(shown)),
        f"## Cross-patient study (cross_patient.csv): {method}",
        _markdown(_cells(cross_patient)),
        "## Every method on every fold (methods_per_fold.csv)",
        f"`sfm_abs_rel_ratio`: {method}'s SfM abs_rel over the row's.",
        _markdown(_cells(per_fold)),
        *_fused_section(fused, fused_method),
        "## Figures",
        "\n\n".join(f"![{title}]({name})" for title, name in figures.items()),
    ]
    return "\n\n".join(parts) + "\n"
