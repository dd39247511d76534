"""The study across folds and methods (paper, "Cross-patient Study", "Comparison Study" and
"Ablation Study"): Table I, the cross-patient table, paired Wilcoxon tests, Fig. 4a, Fig. 4b and
the qualitative Fig. 3.

Input: the per-frame tables of every (fold, method) (``eval_per_frame.parquet``, columns
``fold, method`` then :data:`endodepth.evaluation.fold.FRAME_COLUMNS`) concatenated into one
table. A fold's score is the mean of its per-frame values over all its test frames (all test
videos together); Table I then averages the folds, so that every fold weighs the same whatever
its number of frames. A fold without CT or dense-truth rows gets NaN there, never an error.
"""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import trimesh  # noqa: E402
from scipy.stats import wilcoxon  # noqa: E402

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
from endodepth.training_data.sparse_video import load_sparse_video  # noqa: E402

__all__ = [
    "ALL_FOLDS",
    "PAPER_METHOD",
    "SFM_REFERENCE",
    "bootstrap_mean_ci",
    "cross_patient_table",
    "ct_per_method_boxplot",
    "fold_statistic",
    "fused_models_table",
    "methods_per_fold_figure",
    "methods_per_fold_table",
    "paired_wilcoxon",
    "qualitative_frames",
    "qualitative_rows",
    "qualitative_study_figure",
    "read_per_frame",
    "registered_cloud",
    "study_markdown",
    "table_1",
    "wilcoxon_table",
    "wilcoxon_tables",
]

PAPER_METHOD = "sfl+dcl"
SFM_REFERENCE = "sfm"
"""Table I's reference row: the sparse SfM depth itself, scored only at its own points."""
CT_SCALING = "similarity"
ALL_FOLDS = "all"
"""The ``fold`` of a Wilcoxon test over the frames of every fold together."""
SFM_METRICS = ("abs_rel", "delta_1.25", "delta_1.5625", "delta_1.953125")
DENSE_METRICS = ("abs_rel", "delta_1.25")
CT_METRICS = ("residual_mm",)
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
BOOTSTRAP_BLOCK = 1000
MISSING = "–"
WILCOXON_COLUMNS = [
    "fold",
    "evaluation",
    "scaling",
    "metric",
    "method_a",
    "method_b",
    "n",
    "median_a",
    "median_b",
    "mean_difference",
    "ci_low",
    "ci_high",
    "statistic",
    "p_value",
]


def read_per_frame(path: str | Path, fold: str, method: str) -> pd.DataFrame:
    """The per-frame table of one (fold, method), with its ``fold`` and ``method`` columns.

    A table that names another fold or method is an error (a wrong path in the rule)."""
    table = pd.read_parquet(path)
    for column, value in (("fold", fold), ("method", method)):
        if column in table and len(table) and set(table[column]) != {value}:
            raise ValueError(
                f"{path}: column {column} holds {sorted(set(table[column]))}, expected {value}"
            )
    return table[FRAME_COLUMNS].assign(fold=fold, method=method)[["fold", "method", *FRAME_COLUMNS]]


def _rows(per_frame: pd.DataFrame, evaluation: str, scaling: str, metric: str) -> pd.DataFrame:
    return per_frame[
        (per_frame["evaluation"] == evaluation)
        & (per_frame["scaling"] == scaling)
        & (per_frame["metric"] == metric)
    ]


def fold_statistic(
    per_frame: pd.DataFrame, evaluation: str, scaling: str, metric: str, statistic: str = "mean"
) -> pd.Series:
    """Each (method, fold)'s ``statistic`` (a pandas aggregation: mean, median, count) of one
    metric over the fold's frames: index ``(method, fold)`` of every pair in ``per_frame``, in
    their order, NaN where the fold has no such row."""
    pairs = pd.MultiIndex.from_frame(per_frame[["method", "fold"]].drop_duplicates())
    rows = _rows(per_frame, evaluation, scaling, metric)
    return rows.groupby(["method", "fold"])["value"].agg(statistic).reindex(pairs)


def table_1(per_frame: pd.DataFrame, scaling: str = "depth_scaling") -> pd.DataFrame:
    """Paper Table I (evaluation against SfM) with the dense-truth and CT scores beside it.

    One row per method (in order of appearance): the mean over folds of each fold's per-frame
    mean of SfM abs_rel and the threshold tests sigma = 1.25, 1.25^2, 1.25^3 (``scaling``: how
    the prediction's scale is set), of the dense-truth and sparse-truth (true depth at the SfM
    points) abs_rel and delta_1.25 (same scaling) and of the CT residual (mm, Fig. 4);
    ``<column>_std`` the standard deviation across folds (NaN for one fold) and
    ``<evaluation>_folds`` the number of folds with values. The :data:`SFM_REFERENCE` row has
    sparse-truth values only.
    """
    blocks = [
        ("sfm", scaling, SFM_METRICS),
        ("dense_truth", scaling, DENSE_METRICS),
        ("sparse_truth", scaling, DENSE_METRICS),
    ]
    columns = {}
    for evaluation, block_scaling, metrics in [*blocks, ("ct", CT_SCALING, CT_METRICS)]:
        by_method = {
            metric: fold_statistic(per_frame, evaluation, block_scaling, metric).groupby(
                level="method", sort=False
            )
            for metric in metrics
        }
        for metric, folds in by_method.items():
            columns[f"{evaluation}_{metric}"] = folds.mean()
            columns[f"{evaluation}_{metric}_std"] = folds.std()
        columns[f"{evaluation}_folds"] = by_method[metrics[0]].count()
    return pd.DataFrame(columns).rename_axis("method").reset_index()


def cross_patient_table(
    per_frame: pd.DataFrame,
    method: str = PAPER_METHOD,
    scaling: str = "depth_scaling",
    max_abs_rel: float = 0.15,
    min_delta: float = 0.80,
) -> pd.DataFrame:
    """The paper's Cross-patient Study for one method: one row per fold (test patient).

    Columns: per-frame means of SfM abs_rel and delta_1.25 and of dense-truth abs_rel
    (``scaling``), the CT residual's mean and median (mm, Fig. 4a), the mean TRE (mm), the SfM
    and CT frame counts, and the bars ``sfm_abs_rel_ok`` (abs_rel <= ``max_abs_rel``) and
    ``sfm_delta_1.25_ok`` (delta_1.25 >= ``min_delta``). Then the rows ``mean``, ``std``,
    ``min``, ``max`` across folds of the score columns (counts and bars left empty there).
    """
    rows = per_frame[per_frame["method"] == method]

    def of(evaluation: str, block_scaling: str, metric: str, statistic: str = "mean"):
        values = fold_statistic(rows, evaluation, block_scaling, metric, statistic)
        return values.droplevel("method")

    scores = pd.DataFrame(
        {
            "sfm_abs_rel": of("sfm", scaling, "abs_rel"),
            "sfm_delta_1.25": of("sfm", scaling, "delta_1.25"),
            "dense_truth_abs_rel": of("dense_truth", scaling, "abs_rel"),
            "ct_residual_mm_mean": of("ct", CT_SCALING, "residual_mm"),
            "ct_residual_mm_median": of("ct", CT_SCALING, "residual_mm", "median"),
            "ct_tre_mm_mean": of("ct", CT_SCALING, "tre_mm"),
        }
    )
    counts = pd.DataFrame(
        {
            "sfm_frames": of("sfm", scaling, "abs_rel", "count"),
            "ct_frames": of("ct", CT_SCALING, "residual_mm", "count"),
        }
    )
    bars = pd.DataFrame(
        {
            "sfm_abs_rel_ok": scores["sfm_abs_rel"] <= max_abs_rel,
            "sfm_delta_1.25_ok": scores["sfm_delta_1.25"] >= min_delta,
        }
    )
    folds = pd.concat(
        [scores, counts.fillna(0).astype("Int64"), bars.astype("boolean")], axis=1
    ).rename_axis("fold")
    summary = scores.agg(["mean", "std", "min", "max"]).rename_axis("fold")
    return pd.concat([folds, summary]).reset_index()[["fold", *folds.columns]]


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


def methods_per_fold_table(
    per_frame: pd.DataFrame, method: str = PAPER_METHOD, scaling: str = "depth_scaling"
) -> pd.DataFrame:
    """Every method on every fold: the comparison of Table I before the mean over folds.

    One row per (fold, method), in the order of ``per_frame``: the fold's per-frame means of
    SfM abs_rel and delta_1.25 and dense-truth abs_rel (``scaling``) and the CT residual (mm),
    and ``sfm_abs_rel_ratio``, ``method``'s SfM abs_rel over the row's (at most 0.5 where
    ``method`` has half the error or less; 1 on its own rows).
    """
    scores = (
        pd.DataFrame(
            {
                "sfm_abs_rel": fold_statistic(per_frame, "sfm", scaling, "abs_rel"),
                "sfm_delta_1.25": fold_statistic(per_frame, "sfm", scaling, "delta_1.25"),
                "dense_truth_abs_rel": fold_statistic(per_frame, "dense_truth", scaling, "abs_rel"),
                "ct_residual_mm": fold_statistic(per_frame, "ct", CT_SCALING, "residual_mm"),
            }
        )
        .swaplevel()
        .sort_index(level="fold", sort_remaining=False)
    )
    reference = scores["sfm_abs_rel"].xs(method, level="method")
    ratio = reference.reindex(scores.index.get_level_values("fold")).to_numpy()
    scores["sfm_abs_rel_ratio"] = ratio / scores["sfm_abs_rel"].to_numpy()
    return scores.reset_index()[["fold", "method", *scores.columns]]


def methods_per_fold_figure(per_fold: pd.DataFrame, path: Path, max_abs_rel: float = 0.15) -> None:
    """Grouped bars of :func:`methods_per_fold_table`: each fold's SfM-based abs_rel (left) and
    CT residual (right, mm) per method, with the cross-patient bar ``max_abs_rel``."""
    folds = list(dict.fromkeys(per_fold["fold"]))
    methods = list(dict.fromkeys(per_fold["method"]))
    table = per_fold.set_index(["fold", "method"])
    width = 0.8 / len(methods)
    figure, axes = plt.subplots(1, 2, figsize=(5 + 1.6 * len(folds), 4))
    for axis, column, title in (
        (axes[0], "sfm_abs_rel", "SfM-based abs rel"),
        (axes[1], "ct_residual_mm", "CT residual (mm)"),
    ):
        for i, method in enumerate(methods):
            values = [table[column].get((fold, method), np.nan) for fold in folds]
            axis.bar(
                np.arange(len(folds)) + (i - (len(methods) - 1) / 2) * width,
                values,
                width,
                label=method,
            )
        axis.set_xticks(np.arange(len(folds)), [f.removeprefix("fold_") for f in folds])
        axis.set_title(title)
        axis.set_xlabel("test patient")
    axes[0].axhline(
        max_abs_rel, color="black", linestyle="--", linewidth=1, label=f"bar {max_abs_rel}"
    )
    axes[0].legend(fontsize=8)
    figure.suptitle("Every method on every fold (methods_per_fold.csv)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def bootstrap_mean_ci(
    values: np.ndarray, resamples: int = 10000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``values: (N,)``: ``resamples``
    resamples with replacement drawn by ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    means = [
        values[
            rng.integers(0, len(values), (min(BOOTSTRAP_BLOCK, resamples - start), len(values)))
        ].mean(axis=1)
        for start in range(0, resamples, BOOTSTRAP_BLOCK)
    ]
    low, high = np.percentile(np.concatenate(means), [50 * (1 - level), 50 * (1 + level)])
    return float(low), float(high)


def paired_wilcoxon(
    per_frame: pd.DataFrame,
    fold: str,
    method_a: str,
    method_b: str,
    evaluation: str = "ct",
    scaling: str = CT_SCALING,
    metric: str = "residual_mm",
    resamples: int = 10000,
    seed: int = 0,
) -> dict[str, object]:
    """Paired Wilcoxon signed-rank test of two methods on one fold (paper Fig. 4b: "the
    difference between the residual errors ... [is] statistically significant (p < .001)"), or
    on the frames of all folds together when ``fold`` is :data:`ALL_FOLDS`.

    The frames are paired by ``(fold, video, frame)`` (inner join; ``n`` pairs, in that order,
    so that the row order of ``per_frame`` changes nothing). ``mean_difference``
    is the mean of a - b, ``ci_low``, ``ci_high`` its 95 % bootstrap interval
    (:func:`bootstrap_mean_ci`). With fewer than 2 pairs, or a - b zero everywhere, the test
    has no answer: statistic, p-value (and the interval below 2 pairs) are NaN.
    """

    keys = ["fold", "video", "frame"]

    def values(method: str) -> pd.DataFrame:
        rows = _rows(per_frame, evaluation, scaling, metric)
        rows = rows[rows["method"] == method]
        if fold != ALL_FOLDS:
            rows = rows[rows["fold"] == fold]
        return rows[[*keys, "value"]]

    pairs = (
        values(method_a)
        .merge(values(method_b), on=keys, suffixes=("_a", "_b"), validate="one_to_one")
        .sort_values(keys)
    )
    a, b = pairs["value_a"].to_numpy(), pairs["value_b"].to_numpy()
    difference = a - b
    ci, statistic, p_value = (np.nan, np.nan), np.nan, np.nan
    if len(pairs) >= 2:
        ci = bootstrap_mean_ci(difference, resamples, seed)
        if np.any(difference != 0):
            test = wilcoxon(a, b)
            statistic, p_value = float(test.statistic), float(test.pvalue)
    return {
        "fold": fold,
        "evaluation": evaluation,
        "scaling": scaling,
        "metric": metric,
        "method_a": method_a,
        "method_b": method_b,
        "n": len(pairs),
        "median_a": pairs["value_a"].median(),
        "median_b": pairs["value_b"].median(),
        "mean_difference": pd.Series(difference, dtype=float).mean(),
        "ci_low": ci[0],
        "ci_high": ci[1],
        "statistic": statistic,
        "p_value": p_value,
    }


def wilcoxon_table(
    per_frame: pd.DataFrame,
    fold: str,
    methods: list[str],
    scaling: str = "depth_scaling",
    resamples: int = 10000,
    seed: int = 0,
) -> pd.DataFrame:
    """:func:`paired_wilcoxon` of every pair of ``methods`` (in their order: the first is
    ``method_a`` of its pairs) on one fold, for the CT residual (Fig. 4b), the dense-truth
    abs_rel (the walls, where the paper sees DCL help most) and the SfM abs_rel (Table I)."""
    tests = [("ct", CT_SCALING, "residual_mm"), ("dense_truth", scaling, "abs_rel")]
    tests.append(("sfm", scaling, "abs_rel"))
    return pd.DataFrame(
        [
            paired_wilcoxon(per_frame, fold, a, b, *test, resamples=resamples, seed=seed)
            for test in tests
            for a, b in combinations(methods, 2)
        ],
        columns=WILCOXON_COLUMNS,
    )


def wilcoxon_tables(
    per_frame: pd.DataFrame,
    folds: list[str],
    methods: list[str],
    scaling: str = "depth_scaling",
    resamples: int = 10000,
    seed: int = 0,
) -> pd.DataFrame:
    """:func:`wilcoxon_table` of each of ``folds``, then of all their frames together (fold
    :data:`ALL_FOLDS`): whether a difference between two methods holds across test patients."""
    return pd.concat(
        [
            wilcoxon_table(per_frame, fold, methods, scaling, resamples, seed)
            for fold in [*folds, ALL_FOLDS]
        ],
        ignore_index=True,
    )


def ct_per_method_boxplot(
    per_frame: pd.DataFrame,
    fold: str,
    methods: list[str],
    tests: pd.DataFrame,
    path: Path,
    reference: str = PAPER_METHOD,
) -> None:
    """Paper Fig. 4b: box plots of the per-frame CT residual (mm) of each method on one fold,
    each labelled with the p-value of its paired Wilcoxon test against ``reference`` (from
    ``tests``, :func:`wilcoxon_table`). Methods without CT rows there get no box."""
    residuals = _rows(per_frame, "ct", CT_SCALING, "residual_mm")
    residuals = residuals[residuals["fold"] == fold]
    ct_tests = tests[
        (tests["fold"] == fold) & (tests["evaluation"] == "ct") & (tests["metric"] == "residual_mm")
    ]
    labels, values = [], []
    for method in methods:
        method_values = residuals.loc[residuals["method"] == method, "value"].to_numpy()
        if not len(method_values):
            continue
        pair = ct_tests[
            ((ct_tests["method_a"] == reference) & (ct_tests["method_b"] == method))
            | ((ct_tests["method_a"] == method) & (ct_tests["method_b"] == reference))
        ]
        note = "reference" if method == reference else f"p = {pair['p_value'].iloc[0]:.1e}"
        labels.append(f"{method}\n{note}")
        values.append(method_values)
    patient = fold.removeprefix("fold_")
    xlabel = f"method, test patient {patient}\n(p: paired Wilcoxon test vs {reference})"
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


def _mean_and_std(table: pd.DataFrame) -> pd.DataFrame:
    """Table I for the Markdown: each ``X`` with its ``X_std`` as one cell "mean ± std"."""
    shown = table.drop(columns=[c for c in table if c.endswith("_std")])
    for column in shown:
        if f"{column}_std" in table:
            shown[column] = [
                MISSING if pd.isna(m) else f"{m:.3f}" if pd.isna(s) else f"{m:.3f} ± {s:.3f}"
                for m, s in zip(table[column], table[f"{column}_std"], strict=True)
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
    cross_patient: pd.DataFrame,
    tests: pd.DataFrame,
    per_fold: pd.DataFrame,
    figures: dict[str, str],
    method: str = PAPER_METHOD,
    scaling: str = "depth_scaling",
    fused: pd.DataFrame | None = None,
    fused_method: str = PAPER_METHOD,
) -> str:
    """The text of ``results/study/study.md``: Table I, the cross-patient table, every method
    on every fold, the Wilcoxon tests (p-values in scientific notation), the fused models (:func:`fused_models_table`,
    with a link to each video's ``figure.png``) and links to the figures (``{title: file
    name}``). ``fused_method``: the method the fused models come from."""
    tests = tests.assign(p_value=[f"{p:.2e}" if pd.notna(p) else MISSING for p in tests["p_value"]])
    parts = [
        "# Study across folds and methods",
        "Made by the `study` rule from `results/fold_*/**/eval_per_frame.parquet`; the same "
        "numbers are in the CSV files beside this one.",
        f"## Table I (table_1.csv): mean ± std across folds, scaling: {scaling}",
        "Each fold's score is the mean over its test frames; `*_folds`: folds with values. "
        "`sparse_truth`: the true depth at the SfM points only; the row `sfm` is the sparse SfM "
        "depth itself, which only those columns can score.",
        _markdown(_cells(_mean_and_std(table))),
        f"## Cross-patient study (cross_patient.csv): {method}",
        _markdown(_cells(cross_patient)),
        "## Every method on every fold (methods_per_fold.csv)",
        f"`sfm_abs_rel_ratio`: {method}'s SfM abs_rel over the row's.",
        _markdown(_cells(per_fold)),
        "## Paired Wilcoxon signed-rank tests (wilcoxon.csv)",
        "On each fold, then on the frames of all folds together (fold `all`); frames paired by "
        "(fold, video, frame); mean_difference = a - b with its 95 % bootstrap interval "
        "[ci_low, ci_high].",
        _markdown(_cells(tests)),
        *_fused_section(fused, fused_method),
        "## Figures",
        "\n\n".join(f"![{title}]({name})" for title, name in figures.items()),
    ]
    return "\n\n".join(parts) + "\n"
