"""The study across folds, methods and seeds: runs, folds, Table I, the comparisons (Wilcoxon or
paired t, Holm), the cross-patient table, every method on every fold, figures."""

from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest
import trimesh
from scipy import stats

from endodepth.evaluation import study
from endodepth.evaluation.report import QualitativeFiles
from endodepth.evaluation.statistics import holm, signed_rank
from endodepth.evaluation.study import (
    COMPARED,
    METRICS,
    SFM_REFERENCE,
    comparisons_table,
    cross_patient_table,
    ct_per_method_boxplot,
    fold_table,
    fused_models_table,
    methods_per_fold_figure,
    methods_per_fold_table,
    qualitative_frames,
    qualitative_rows,
    qualitative_study_figure,
    read_per_frame,
    run_table,
    runs_figure,
    study_markdown,
    table_1,
)
from endodepth.training_data.sparse_video import SparseVideo, save_sparse_video

SCALINGS = {
    "sfm": "depth_scaling",
    "dense_truth": "depth_scaling",
    "sparse_truth": "depth_scaling",
    "ct": "similarity",
}


def frames(
    fold, method, evaluation, metric, values, video="v1", scaling=None, seed=0
) -> pd.DataFrame:
    """Per-frame rows of one metric of one run, as read_per_frame returns them: frame i holds
    values[i]."""
    return pd.DataFrame(
        {
            "fold": fold,
            "method": method,
            "seed": seed,
            "video": video,
            "frame": np.arange(len(values)),
            "evaluation": evaluation,
            "scaling": scaling or SCALINGS[evaluation],
            "metric": metric,
            "value": np.asarray(values, dtype=float),
        }
    )


def run_frames(fold, method, seed, scores: dict[str, float], n: int = 4) -> pd.DataFrame:
    """The per-frame rows of one run whose score (mean over its n frames) is ``scores[column]``
    for each column of METRICS given: the frames spread around it."""
    spread = np.linspace(-0.01, 0.01, n)
    parts = []
    for column, score in scores.items():
        evaluation, scaling, metric = METRICS[column]
        values = score + spread
        parts.append(frames(fold, method, evaluation, metric, values, scaling=scaling, seed=seed))
    return pd.concat(parts, ignore_index=True)


def read_png(path: Path) -> np.ndarray:
    assert path.stat().st_size > 0
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and min(image.shape[:2]) > 50
    assert image[..., :3].std() > 0  # something is drawn
    return image


def walsh_median(d: np.ndarray) -> float:
    """The Hodges-Lehmann estimate by brute force: the median of every (d_i + d_j) / 2, i <= j."""
    return float(np.median([(d[i] + d[j]) / 2 for i in range(len(d)) for j in range(i, len(d))]))


@pytest.fixture
def two_folds() -> pd.DataFrame:
    """Fold A (2 frames, CT) and fold B (4 frames, no CT) of two methods, one seed each."""
    parts = [
        frames("fold_A", "sfl+dcl", "sfm", "abs_rel", [0.15, 0.15]),
        frames("fold_A", "sfl+dcl", "sfm", "abs_rel", [5.0, 5.0], scaling="median"),
        frames("fold_A", "sfl+dcl", "sfm", "delta_1.25", [0.7, 0.88]),
        frames("fold_A", "sfl+dcl", "dense_truth", "abs_rel", [0.2, 0.4]),
        frames("fold_A", "sfl+dcl", "ct", "residual_mm", [0.3, 0.5]),
        frames("fold_A", "sfl+dcl", "ct", "tre_mm", [2.0, 3.0]),
        frames("fold_B", "sfl+dcl", "sfm", "abs_rel", [0.2, 0.2, 0.1, 0.2]),
        frames("fold_B", "sfl+dcl", "sfm", "delta_1.25", [0.875] * 4),
        frames("fold_A", "sfl", "sfm", "abs_rel", [0.4, 0.4]),
        frames("fold_B", "sfl", "sfm", "abs_rel", [0.6, 0.6, 0.6, 0.6]),
    ]
    return pd.concat(parts, ignore_index=True)


SEEDED_FOLDS = ("fold_A", "fold_B", "fold_C")


def seeded_scores() -> dict[tuple[str, str, int], dict[str, float]]:
    """The scores of every run of a seeded study: methods a and b with seeds 0, 1, 2 and method
    c with seed 0 on three folds, b 0.01 to 0.03 worse than a on every run; fold C has no CT."""
    rng = np.random.default_rng(0)
    scores = {}
    for fold in SEEDED_FOLDS:
        base = rng.uniform(0.1, 0.3)
        for seed in (0, 1, 2):
            a = {column: base + rng.normal(0, 0.02) for column in COMPARED}
            scores[fold, "a", seed] = a
            scores[fold, "b", seed] = {c: v + rng.uniform(0.01, 0.03) for c, v in a.items()}
        scores[fold, "c", 0] = {column: base + rng.normal(0.05, 0.02) for column in COMPARED}
    for key, run in scores.items():
        if key[0] == "fold_C":
            del run["ct_residual_mm"]
    return scores


@pytest.fixture
def seeded() -> pd.DataFrame:
    """The per-frame rows of seeded_scores, a different number of frames per run."""
    parts = [
        run_frames(fold, method, seed, scores, n=2 + 3 * seed + i % 4)
        for i, ((fold, method, seed), scores) in enumerate(seeded_scores().items())
    ]
    return pd.concat(parts, ignore_index=True)


def seed_differences(a: str, b: str, column: str) -> np.ndarray:
    """a - b of each (fold, seed) where both have ``column``, from seeded_scores."""
    scores = seeded_scores()
    return np.array(
        [
            scores[fold, a, seed][column] - scores[fold, b, seed][column]
            for fold in SEEDED_FOLDS
            for seed in (0, 1, 2)
            if column in scores[fold, a, seed]
        ]
    )


def fold_means(method: str, column: str) -> np.ndarray:
    """Each fold's mean over the seeds of ``method`` (NaN without ``column``), seeded_scores."""
    scores = seeded_scores()
    return np.array(
        [
            np.mean(
                [
                    s.get(column, np.nan)
                    for (f, m, _), s in scores.items()
                    if (f, m) == (fold, method)
                ]
            )
            for fold in SEEDED_FOLDS
        ]
    )


# Runs and folds


def test_a_run_scores_the_mean_of_its_frames(two_folds):
    runs = run_table(two_folds)
    assert runs[["fold", "method", "seed"]].values.tolist() == [
        ["fold_A", "sfl+dcl", 0],
        ["fold_B", "sfl+dcl", 0],
        ["fold_A", "sfl", 0],
        ["fold_B", "sfl", 0],
    ]
    runs = runs.set_index(["fold", "method"])
    assert list(runs.columns) == ["seed", *METRICS]
    # The median-scaling rows of 5.0 are another scaling: not in the depth_scaling score.
    assert runs.loc[("fold_A", "sfl+dcl"), "sfm_abs_rel"] == pytest.approx(0.15)
    assert runs.loc[("fold_A", "sfl+dcl"), "sfm_delta_1.25"] == pytest.approx(0.79)
    assert runs.loc[("fold_A", "sfl+dcl"), "dense_truth_abs_rel"] == pytest.approx(0.3)
    assert runs.loc[("fold_A", "sfl+dcl"), "ct_residual_mm"] == pytest.approx(0.4)
    assert runs.loc[("fold_A", "sfl+dcl"), "ct_tre_mm"] == pytest.approx(2.5)
    assert runs.loc[("fold_B", "sfl+dcl"), "sfm_abs_rel"] == pytest.approx(0.175)
    assert np.isnan(runs.loc[("fold_B", "sfl+dcl"), "ct_residual_mm"])  # fold B has no CT
    assert runs["sparse_truth_abs_rel"].isna().all()
    median = run_table(two_folds, "median").set_index(["fold", "method"])
    assert median.loc[("fold_A", "sfl+dcl"), "sfm_abs_rel"] == pytest.approx(5.0)
    assert np.isnan(median.loc[("fold_B", "sfl+dcl"), "sfm_abs_rel"])
    # The CT scores keep their own scaling (similarity) whatever the study's.
    assert median.loc[("fold_A", "sfl+dcl"), "ct_residual_mm"] == pytest.approx(0.4)


def test_runs_are_the_fold_method_and_seed(seeded):
    runs = run_table(seeded)
    assert len(runs) == 3 * 7
    runs = runs.set_index(["fold", "method", "seed"])
    for key, scores in seeded_scores().items():
        for column in COMPARED:
            assert runs.loc[key, column] == pytest.approx(scores.get(column, np.nan), nan_ok=True)
    # The seeds share video and frame numbers: a run averages its own seed's frames only.
    run = seeded[(seeded["fold"] == "fold_B") & (seeded["method"] == "b") & (seeded["seed"] == 2)]
    sfm = run[(run["evaluation"] == "sfm") & (run["metric"] == "abs_rel")]
    assert runs.loc[("fold_B", "b", 2), "sfm_abs_rel"] == pytest.approx(sfm["value"].mean())


def test_a_fold_scores_the_mean_of_its_seeds_whatever_their_frames():
    parts = [
        run_frames("fold_A", "m", 0, {"sfm_abs_rel": 0.1}, n=2),
        run_frames("fold_A", "m", 1, {"sfm_abs_rel": 0.2}, n=40),
        run_frames("fold_A", "m", 2, {"sfm_abs_rel": 0.4}, n=5),
        run_frames("fold_A", "one", 0, {"sfm_abs_rel": 0.3}),
    ]
    folds = fold_table(run_table(pd.concat(parts, ignore_index=True))).set_index("method")
    assert folds.loc["m", "seeds"] == 3 and folds.loc["one", "seeds"] == 1
    assert folds.loc["m", "sfm_abs_rel"] == pytest.approx(np.mean([0.1, 0.2, 0.4]))
    assert folds.loc["m", "sfm_abs_rel_seed_sd"] == pytest.approx(np.std([0.1, 0.2, 0.4], ddof=1))
    assert np.isnan(folds.loc["one", "sfm_abs_rel_seed_sd"])  # one seed: no spread
    assert np.isnan(folds.loc["m", "ct_residual_mm_seed_sd"])  # no CT rows


# Table I


def test_table_1_averages_the_fold_scores_with_a_t_interval(two_folds):
    table = table_1(run_table(two_folds)).set_index("method")
    assert list(table.index) == ["sfl+dcl", "sfl"]
    assert table.loc["sfl+dcl", "seeds"] == 1
    # Fold scores 0.15 and 0.175 (the median-scaling rows of 5.0 are another table).
    assert table.loc["sfl+dcl", "sfm_abs_rel"] == pytest.approx(0.1625)
    interval = stats.t.interval(0.95, 1, loc=0.1625, scale=stats.sem([0.15, 0.175]))
    assert table.loc["sfl+dcl", ["sfm_abs_rel_low", "sfm_abs_rel_high"]].tolist() == (
        pytest.approx(interval)
    )
    # Fold scores 0.79 and 0.875: the mean over folds, not over the six frames (0.8467).
    assert table.loc["sfl+dcl", "sfm_delta_1.25"] == pytest.approx(0.8325)
    assert table.loc["sfl", "sfm_abs_rel"] == pytest.approx(0.5)
    assert table.loc["sfl+dcl", "sfm_abs_rel_folds"] == 2
    # Only fold A has dense truth and CT: one fold, no interval.
    assert table.loc["sfl+dcl", "dense_truth_abs_rel"] == pytest.approx(0.3)
    assert table.loc["sfl+dcl", "ct_residual_mm"] == pytest.approx(0.4)
    assert table.loc["sfl+dcl", ["dense_truth_abs_rel_folds", "ct_residual_mm_folds"]].tolist() == [
        1,
        1,
    ]
    assert np.isnan(table.loc["sfl+dcl", ["ct_residual_mm_low", "ct_residual_mm_high"]]).all()
    assert np.isnan(table.loc["sfl", "ct_residual_mm"])
    assert table.loc["sfl", "ct_residual_mm_folds"] == 0
    assert np.isnan(table.loc["sfl+dcl", "sfm_abs_rel_seed_sd"])  # one seed


def test_table_1_weighs_a_fold_of_300_frames_as_one_of_50():
    parts = [
        run_frames("fold_A", "m", 0, {"sfm_abs_rel": 0.1}, n=300),
        run_frames("fold_B", "m", 0, {"sfm_abs_rel": 0.3}, n=50),
        run_frames("fold_C", "m", 0, {"sfm_abs_rel": 0.2}, n=100),
    ]
    per_frame = pd.concat(parts, ignore_index=True)
    row = table_1(run_table(per_frame)).iloc[0]
    assert row["sfm_abs_rel"] == pytest.approx(0.2)  # the frames' mean would be 0.144
    assert per_frame["value"].mean() == pytest.approx((300 * 0.1 + 50 * 0.3 + 100 * 0.2) / 450)
    folds = [0.1, 0.3, 0.2]
    expected = stats.t.interval(0.95, 2, loc=np.mean(folds), scale=stats.sem(folds))
    assert (row["sfm_abs_rel_low"], row["sfm_abs_rel_high"]) == pytest.approx(expected)
    assert row["sfm_abs_rel_folds"] == 3


def test_table_1_interval_is_over_folds_so_more_frames_do_not_narrow_it(seeded):
    before = table_1(run_table(seeded))
    # Every run of a on fold A gets 200 more frames with its own mean: the runs do not change.
    more = [
        run_frames(f, m, s, scores, n=200).assign(frame=lambda t: t["frame"] + 1000)
        for (f, m, s), scores in seeded_scores().items()
        if (f, m) == ("fold_A", "a")
    ]
    after = table_1(run_table(pd.concat([seeded, *more], ignore_index=True)))
    pd.testing.assert_frame_equal(after, before, rtol=1e-9)
    a = before.set_index("method").loc["a"]
    means = fold_means("a", "sfm_abs_rel")
    expected = stats.t.interval(0.95, 2, loc=means.mean(), scale=stats.sem(means))
    assert a["sfm_abs_rel"] == pytest.approx(means.mean())
    assert (a["sfm_abs_rel_low"], a["sfm_abs_rel_high"]) == pytest.approx(expected)


def test_table_1_seed_spread_is_the_standard_deviation_over_seeds(seeded):
    table = table_1(run_table(seeded)).set_index("method")
    assert table["seeds"].to_dict() == {"a": 3, "b": 3, "c": 1}
    scores = seeded_scores()
    for column in COMPARED:
        spreads = [
            np.std([scores[fold, "b", seed][column] for seed in (0, 1, 2)], ddof=1)
            for fold in SEEDED_FOLDS
            if column in scores[fold, "b", 0]
        ]
        assert table.loc["b", f"{column}_seed_sd"] == pytest.approx(np.mean(spreads))
        assert np.isnan(table.loc["c", f"{column}_seed_sd"])
    assert table.loc["a", "ct_residual_mm_folds"] == 2  # fold C has no CT


def test_table_1_has_the_sfm_reference_row_at_the_sparse_points_only(two_folds):
    reference = frames("fold_A", SFM_REFERENCE, "sparse_truth", "abs_rel", [0.02, 0.04])
    ours = frames("fold_A", "sfl+dcl", "sparse_truth", "abs_rel", [0.1, 0.2])
    table = table_1(run_table(pd.concat([two_folds, ours, reference]))).set_index("method")
    assert list(table.index) == ["sfl+dcl", "sfl", SFM_REFERENCE]
    assert table.loc[SFM_REFERENCE, "sparse_truth_abs_rel"] == pytest.approx(0.03)
    assert table.loc["sfl+dcl", "sparse_truth_abs_rel"] == pytest.approx(0.15)
    others = [c for c in METRICS if not c.startswith("sparse_truth")]
    assert np.isnan(table.loc[SFM_REFERENCE, others].astype(float)).all()
    assert table.loc[SFM_REFERENCE, [f"{c}_folds" for c in others]].eq(0).all()
    assert table.loc[SFM_REFERENCE, "sparse_truth_abs_rel_folds"] == 1


def test_table_1_scaling_picks_the_rows(two_folds):
    table = table_1(run_table(two_folds, "median")).set_index("method")
    assert table.loc["sfl+dcl", "sfm_abs_rel"] == pytest.approx(5.0)
    assert table.loc["sfl+dcl", "sfm_abs_rel_folds"] == 1


# Comparisons


def test_comparisons_pair_the_runs_by_fold_and_seed_with_wilcoxon(seeded):
    runs = run_table(seeded)
    table = comparisons_table(runs, [("a", "b")]).set_index("metric")
    assert list(table.index) == list(COMPARED)
    assert (table["test"] == "Wilcoxon signed-rank").all()
    for column in COMPARED:
        d = seed_differences("a", "b", column)
        row = table.loc[column]
        assert row["n"] == len(d) == (6 if column == "ct_residual_mm" else 9)
        assert row["estimate"] == pytest.approx(walsh_median(d))
        assert row["p_value"] == pytest.approx(stats.wilcoxon(d).pvalue)
        reference = signed_rank(d)
        assert (row["low"], row["high"]) == pytest.approx((reference.low, reference.high))
        assert row["low"] < 0 and row["high"] < 0  # b is about 0.02 worse on every run
    # Pairing by (fold, seed), not by row order: any order of the runs gives the same table.
    shuffled = comparisons_table(runs.sample(frac=1.0, random_state=3), [("a", "b")])
    pd.testing.assert_frame_equal(shuffled.set_index("metric"), table)
    # Pairing a's seed s with b's seed s + 1 instead would give another estimate.
    scores = seeded_scores()
    mispaired = [
        scores[fold, "a", seed]["sfm_abs_rel"] - scores[fold, "b", (seed + 1) % 3]["sfm_abs_rel"]
        for fold in SEEDED_FOLDS
        for seed in (0, 1, 2)
    ]
    assert walsh_median(np.array(mispaired)) != pytest.approx(table.loc["sfm_abs_rel", "estimate"])


def test_comparisons_fall_back_to_a_paired_t_test_over_folds_with_one_seed(seeded):
    table = comparisons_table(run_table(seeded), [("a", "c")]).set_index("metric")
    assert (table["test"] == "paired t-test").all()
    for column in COMPARED:
        a, c = fold_means("a", column), fold_means("c", column)
        keep = ~np.isnan(a - c)
        row = table.loc[column]
        assert row["n"] == keep.sum() == (2 if column == "ct_residual_mm" else 3)
        assert row["estimate"] == pytest.approx(np.mean(a[keep] - c[keep]))
        reference = stats.ttest_rel(a[keep], c[keep])
        assert row["p_value"] == pytest.approx(reference.pvalue)
        interval = reference.confidence_interval(0.95)
        assert (row["low"], row["high"]) == pytest.approx((interval.low, interval.high))
        assert np.isnan(row["seed_sd_b"]) and row["seed_sd_a"] > 0


def test_comparisons_fall_back_when_the_seeds_differ_in_a_fold(seeded):
    missing = (seeded["fold"] == "fold_C") & (seeded["method"] == "b") & (seeded["seed"] == 2)
    table = comparisons_table(run_table(seeded[~missing]), [("a", "b")]).set_index("metric")
    assert (table["test"] == "paired t-test").all()
    assert table.loc["sfm_abs_rel", "n"] == 3
    scores = seeded_scores()
    b_c = np.mean([scores["fold_C", "b", seed]["sfm_abs_rel"] for seed in (0, 1)])
    a, b = fold_means("a", "sfm_abs_rel"), fold_means("b", "sfm_abs_rel")
    b[2] = b_c  # fold C's score of b: the mean of its seeds 0 and 1
    assert table.loc["sfm_abs_rel", "estimate"] == pytest.approx(np.mean(a - b))


def test_comparisons_of_one_seed_each_test_the_folds(two_folds):
    table = comparisons_table(run_table(two_folds), [("sfl+dcl", "sfl")]).set_index("metric")
    assert (table["test"] == "paired t-test").all()
    assert table.loc["sfm_abs_rel", "n"] == 2
    assert table.loc["sfm_abs_rel", "estimate"] == pytest.approx(np.mean([0.15 - 0.4, 0.175 - 0.6]))
    assert table.loc["sfm_abs_rel", "p_value"] == pytest.approx(
        stats.ttest_rel([0.15, 0.175], [0.4, 0.6]).pvalue
    )
    # sfl has no dense-truth or CT rows: no pairs, no test, not in the Holm family.
    assert table.loc["ct_residual_mm", "n"] == 0
    assert np.isnan(
        table.loc["ct_residual_mm", ["estimate", "p_value", "p_holm"]].astype(float)
    ).all()
    assert table.loc["sfm_abs_rel", "p_holm"] == pytest.approx(table.loc["sfm_abs_rel", "p_value"])


def test_comparisons_are_one_holm_family(seeded):
    pairs = [("a", "b"), ("a", "c"), ("b", "c")]
    runs = run_table(seeded)
    table = comparisons_table(runs, pairs)
    assert list(table.columns) == [
        "a",
        "b",
        "metric",
        "test",
        "n",
        "estimate",
        "low",
        "high",
        "p_value",
        "p_holm",
        "seed_sd_a",
        "seed_sd_b",
    ]
    assert list(zip(table["a"], table["b"], strict=True)) == [p for p in pairs for _ in COMPARED]
    assert table["metric"].tolist() == list(COMPARED) * 3
    np.testing.assert_allclose(table["p_holm"], holm(table["p_value"].to_numpy()))
    assert (table["p_holm"] >= table["p_value"]).all()
    # Each pair's row is the pair's own test: the family only changes p_holm.
    alone = comparisons_table(runs, [("a", "c")])
    together = table[(table["a"] == "a") & (table["b"] == "c")].reset_index(drop=True)
    pd.testing.assert_frame_equal(together.drop(columns="p_holm"), alone.drop(columns="p_holm"))
    spread = table_1(runs).set_index("method")
    row = table.iloc[0]
    assert row["seed_sd_a"] == pytest.approx(spread.loc["a", "sfm_abs_rel_seed_sd"])
    assert row["seed_sd_b"] == pytest.approx(spread.loc["b", "sfm_abs_rel_seed_sd"])


def test_comparisons_without_pairs_are_an_empty_table(two_folds):
    table = comparisons_table(run_table(two_folds), [])
    assert table.empty and {"p_value", "p_holm", "seed_sd_a"} <= set(table.columns)


# Cross-patient study, every method on every fold


def test_cross_patient_rows_bars_and_summary(two_folds):
    table = cross_patient_table(run_table(two_folds), "sfl+dcl").set_index("fold")
    assert list(table.index) == ["fold_A", "fold_B", "mean", "low", "high", "min", "max"]
    assert table.loc["fold_A", "sfm_abs_rel"] == pytest.approx(0.15)
    assert table.loc["fold_A", "seeds"] == 1
    # abs_rel <= 0.15 passes at 0.15, fails at 0.175; delta_1.25 >= 0.80 fails at 0.79.
    assert table.loc["fold_A", "sfm_abs_rel_ok"]
    assert not table.loc["fold_B", "sfm_abs_rel_ok"]
    assert not table.loc["fold_A", "sfm_delta_1.25_ok"]
    assert table.loc["fold_B", "sfm_delta_1.25_ok"]
    assert table.loc["fold_A", "ct_residual_mm"] == pytest.approx(0.4)
    assert table.loc["fold_A", "ct_tre_mm"] == pytest.approx(2.5)
    assert np.isnan(table.loc["fold_B", "ct_residual_mm"])
    delta = [0.79, 0.875]
    interval = stats.t.interval(0.95, 1, loc=np.mean(delta), scale=stats.sem(delta))
    assert table.loc["mean", "sfm_delta_1.25"] == pytest.approx(0.8325)
    assert table.loc["low", "sfm_delta_1.25"] == pytest.approx(interval[0])
    assert table.loc["high", "sfm_delta_1.25"] == pytest.approx(interval[1])
    assert table.loc["min", "sfm_delta_1.25"] == pytest.approx(0.79)
    assert table.loc["max", "sfm_delta_1.25"] == pytest.approx(0.875)
    # One fold with CT: its mean, no interval.
    assert table.loc["mean", "ct_residual_mm"] == pytest.approx(0.4)
    assert np.isnan(table.loc["low", "ct_residual_mm"])
    for summary in ("mean", "low", "high", "min", "max"):
        assert pd.isna(table.loc[summary, "sfm_abs_rel_ok"])
        assert pd.isna(table.loc[summary, "seeds"])


def test_cross_patient_scores_a_fold_by_the_mean_of_its_seeds(seeded):
    table = cross_patient_table(run_table(seeded), "a", max_abs_rel=1.0).set_index("fold")
    assert table.loc[list(SEEDED_FOLDS), "seeds"].tolist() == [3, 3, 3]
    np.testing.assert_allclose(
        table.loc[list(SEEDED_FOLDS), "sfm_abs_rel"], fold_means("a", "sfm_abs_rel")
    )
    assert table.loc["mean", "sfm_abs_rel"] == pytest.approx(fold_means("a", "sfm_abs_rel").mean())
    assert table.loc[list(SEEDED_FOLDS), "sfm_abs_rel_ok"].all()  # the bar max_abs_rel = 1.0


def test_methods_per_fold_rows_and_ratio(two_folds):
    table = methods_per_fold_table(run_table(two_folds)).set_index(["fold", "method"])
    assert list(table.index) == [
        ("fold_A", "sfl+dcl"),
        ("fold_A", "sfl"),
        ("fold_B", "sfl+dcl"),
        ("fold_B", "sfl"),
    ]
    assert table.loc[("fold_B", "sfl+dcl"), "sfm_abs_rel"] == pytest.approx(0.175)
    assert table.loc[("fold_A", "sfl"), "sfm_abs_rel_ratio"] == pytest.approx(0.15 / 0.4)
    assert table.loc[("fold_B", "sfl"), "sfm_abs_rel_ratio"] == pytest.approx(0.175 / 0.6)
    assert table.loc[("fold_A", "sfl+dcl"), "sfm_abs_rel_ratio"] == pytest.approx(1.0)
    assert table.loc[("fold_A", "sfl+dcl"), "ct_residual_mm"] == pytest.approx(0.4)
    assert np.isnan(table.loc[("fold_B", "sfl+dcl"), "ct_residual_mm"])  # fold B has no CT
    assert table["seeds"].eq(1).all() and table["sfm_abs_rel_seed_sd"].isna().all()


def test_methods_per_fold_with_seeds(seeded):
    table = methods_per_fold_table(run_table(seeded), "a").set_index(["fold", "method"])
    assert table.loc[("fold_B", "b"), "seeds"] == 3
    scores = seeded_scores()
    b = [scores["fold_B", "b", seed]["sfm_abs_rel"] for seed in (0, 1, 2)]
    assert table.loc[("fold_B", "b"), "sfm_abs_rel_seed_sd"] == pytest.approx(np.std(b, ddof=1))
    a = fold_means("a", "sfm_abs_rel")[1]
    assert table.loc[("fold_B", "b"), "sfm_abs_rel_ratio"] == pytest.approx(a / np.mean(b))


def test_methods_per_fold_figure_draws_a_fold_without_ct(two_folds, tmp_path):
    methods_per_fold_figure(methods_per_fold_table(run_table(two_folds)), tmp_path / "m.png")
    image = read_png(tmp_path / "m.png")
    assert image.shape[1] > image.shape[0]  # two panels side by side


def test_read_per_frame_labels_and_checks(tmp_path):
    table = frames("fold_A", "sfl", "sfm", "abs_rel", [0.1]).drop(columns=["method", "seed"])
    table.to_parquet(tmp_path / "t.parquet")
    read = read_per_frame(tmp_path / "t.parquet", "fold_A", "sfl", 2)
    assert list(read.columns[:3]) == ["fold", "method", "seed"]
    assert read[["method", "seed"]].values.tolist() == [["sfl", 2]]
    assert read_per_frame(tmp_path / "t.parquet", "fold_A", "sfl")["seed"].tolist() == [0]
    with pytest.raises(ValueError, match="fold"):
        read_per_frame(tmp_path / "t.parquet", "fold_B", "sfl")
    frames("fold_A", "sfl", "sfm", "abs_rel", [0.1], seed=1).to_parquet(tmp_path / "s.parquet")
    assert read_per_frame(tmp_path / "s.parquet", "fold_A", "sfl", 1)["seed"].tolist() == [1]
    with pytest.raises(ValueError, match="seed"):
        read_per_frame(tmp_path / "s.parquet", "fold_A", "sfl", 0)
    with pytest.raises(ValueError, match="method"):
        read_per_frame(tmp_path / "s.parquet", "fold_A", "sfl+dcl", 1)


# Figures and study.md


def test_figures_and_markdown_without_ct_in_one_fold(two_folds, tmp_path):
    ct_per_method_boxplot(two_folds, "fold_A", ["sfl+dcl", "sfl"], tmp_path / "a.png")
    read_png(tmp_path / "a.png")
    ct_per_method_boxplot(two_folds, "fold_B", ["sfl+dcl", "sfl"], tmp_path / "b.png")
    read_png(tmp_path / "b.png")
    runs = run_table(two_folds)
    table = table_1(runs)
    runs_figure(runs, table, tmp_path / "runs.png")
    read_png(tmp_path / "runs.png")
    comparisons = comparisons_table(runs, [("sfl+dcl", "sfl")])
    cross, per_fold = cross_patient_table(runs), methods_per_fold_table(runs)
    text = study_markdown(table, comparisons, cross, per_fold, {"Fig. 4b": "a.png"})
    for section in (
        "## Table I (table_1.csv)",
        "## Comparisons (comparisons.csv)",
        "## Cross-patient study (cross_patient.csv): sfl+dcl",
        "## Every method on every fold (methods_per_fold.csv)",
        "## Figures",
    ):
        assert section in text
    paper = table.iloc[0]
    abs_rel = f"{paper['sfm_abs_rel']:.3f} [{paper['sfm_abs_rel_low']:.3f}, "
    abs_rel += f"{paper['sfm_abs_rel_high']:.3f}]"
    assert f"| sfl+dcl | 1 | {abs_rel} |" in text
    assert "| sfl | 1 | 0.500 [-0.771, 1.771] | – |" in text
    assert "| 0.300 | 0.300 [" not in text and "| 0.300 |" in text  # one fold: no interval
    assert "| a | b | metric | test | n | estimate | low | high | p_value | p_holm |" in text
    sfm = comparisons.iloc[0]
    cells = [f"{sfm[c]:.3f}" for c in ("estimate", "low", "high")] + [f"{sfm['p_value']:.2g}"] * 2
    # p_holm = p: the family's only test (sfl has no dense-truth or CT rows); no seed spread.
    assert (
        f"| sfl+dcl | sfl | sfm_abs_rel | paired t-test | 2 | {' | '.join(cells)} | – | – |" in text
    )
    assert "| sfl+dcl | sfl | ct_residual_mm | paired t-test | 0 | – | – | – | – | – |" in text
    # The cross-patient row of fold A (its seeds cell left out: a float there, 1.000).
    assert "| 0.150 | 0.790 | 0.300 | 0.400 | 2.500 | True | False |" in text
    assert "| high | – | 0.321 | 1.373 | – | – | – | – | – |" in text
    assert "![Fig. 4b](a.png)" in text
    assert "| fold_B | sfl | 1 | 0.600 | – | – | – | – | 0.292 |" in text


def test_runs_figure_draws_every_run_of_a_seeded_study(seeded, tmp_path):
    runs = run_table(seeded)
    runs_figure(runs, table_1(runs), tmp_path / "runs.png")
    read_png(tmp_path / "runs.png")


def test_fig_4b_boxes_the_frames_of_seed_0_only(seeded, tmp_path, monkeypatch):
    drawn = {}

    def boxplot(values, labels, xlabel, title, path, width):
        drawn.update(values=values, labels=labels, xlabel=xlabel)

    monkeypatch.setattr(study, "residual_boxplot", boxplot)
    ct_per_method_boxplot(seeded, "fold_A", ["a", "b", "c"], tmp_path / "b.png")
    assert len(drawn["values"]) == 3 and "seed 0" in drawn["xlabel"]
    for method, values in zip(["a", "b", "c"], drawn["values"], strict=True):
        run = seeded[(seeded["fold"] == "fold_A") & (seeded["method"] == method)]
        ct = run[(run["evaluation"] == "ct") & (run["metric"] == "residual_mm")]
        np.testing.assert_array_equal(values, ct.loc[ct["seed"] == 0, "value"].to_numpy())
    monkeypatch.undo()
    ct_per_method_boxplot(seeded, "fold_A", ["a", "b", "c"], tmp_path / "b.png")
    read_png(tmp_path / "b.png")


def test_a_study_of_one_method_has_an_empty_comparisons_table_and_still_draws(two_folds, tmp_path):
    one = two_folds[two_folds["method"] == "sfl+dcl"]
    runs = run_table(one)
    assert comparisons_table(runs, []).empty
    ct_per_method_boxplot(one, "fold_A", ["sfl+dcl"], tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000
    runs_figure(runs, table_1(runs), tmp_path / "runs.png")
    read_png(tmp_path / "runs.png")


@pytest.fixture
def qualitative_inputs(tmp_path) -> dict[str, QualitativeFiles]:
    """A 5-frame video, two methods' predictions, CT clouds (method b lacks frame 8), CT box."""
    rng = np.random.default_rng(0)
    h, w, frame_index = 24, 32, np.array([2, 4, 6, 8, 10])
    video = SparseVideo(
        images=rng.integers(0, 255, (5, h, w, 3), dtype=np.uint8),
        mask=np.ones((h, w), bool),
        K=np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]]),
        frame_index=frame_index,
        cam_from_world=np.tile(np.eye(4), (5, 1, 1)),
        points=pd.DataFrame(columns=["point", "x", "y", "z", "track_length", "weight"]),
        observations=pd.DataFrame(columns=["frame_pos", "point", "u", "v", "depth"]),
    )
    save_sparse_video(tmp_path / "sparse", video)
    trimesh.creation.box(extents=(20, 20, 20)).export(tmp_path / "ct.ply")
    files = {}
    for method, ct_frames in (("a", [4, 6, 8, 10]), ("b", [4, 6, 10])):
        depth = rng.uniform(5.0, 20.0, (5, h, w)).astype(np.float32)
        np.savez(
            tmp_path / f"{method}.npz",
            depth=depth,
            frame=frame_index,
            frame_pos=np.arange(5),
            scale=np.ones(5),
        )
        clouds = rng.uniform(-8.0, 8.0, (len(ct_frames), 50, 3))
        np.savez(tmp_path / f"{method}.ct_clouds.npz", frame=np.array(ct_frames), registered=clouds)
        scales = frames("fold_F", method, "ct", "scale", np.full(11, 2.0))
        scales.to_parquet(tmp_path / f"{method}.parquet")
        files[method] = QualitativeFiles(
            tmp_path / f"{method}.npz",
            tmp_path / "sparse",
            tmp_path / f"{method}.parquet",
            ct_clouds=tmp_path / f"{method}.ct_clouds.npz",
            ct_surface=tmp_path / "ct.ply",
        )
    return files


def test_fig_3_shows_the_ct_frames_of_every_method(qualitative_inputs, tmp_path):
    files = list(qualitative_inputs.values())
    assert qualitative_frames(files, np.array([2, 4, 6, 8, 10])) == [4, 6, 10]
    assert qualitative_frames(files, np.array([2, 4, 6, 8, 10]), count=2) == [4, 10]
    rows = qualitative_rows("v1", qualitative_inputs)
    assert [row["a"].title for row in rows] == ["v1 frame 4", "v1 frame 6", "v1 frame 10"]
    prediction = np.load(qualitative_inputs["b"].predictions)["depth"][4]  # frame 10
    np.testing.assert_allclose(rows[2]["b"].depth, 2.0 * prediction)  # the CT scale
    clouds = np.load(qualitative_inputs["b"].ct_clouds)["registered"]
    np.testing.assert_array_equal(rows[2]["b"].registered, clouds[2])
    qualitative_study_figure(rows, tmp_path / "fig_3.png")
    read_png(tmp_path / "fig_3.png")


def test_fig_3_without_ct_spreads_over_the_registered_frames(qualitative_inputs, tmp_path):
    files = {
        m: QualitativeFiles(f.predictions, f.sparse, f.per_frame)
        for m, f in qualitative_inputs.items()
    }
    rows = qualitative_rows("v1", files)
    assert [row["a"].title for row in rows] == ["v1 frame 2", "v1 frame 6", "v1 frame 10"]
    assert rows[0]["a"].registered is None
    qualitative_study_figure(rows, tmp_path / "fig_3.png")
    read_png(tmp_path / "fig_3.png")


def markdown_with(per_frame: pd.DataFrame, fused: pd.DataFrame) -> str:
    """study.md of the study ``per_frame`` with the fused-models table ``fused``."""
    runs = run_table(per_frame)
    return study_markdown(
        table_1(runs),
        comparisons_table(runs, [("sfl+dcl", "sfl")]),
        cross_patient_table(runs),
        methods_per_fold_table(runs),
        {},
        fused=fused,
    )


def fusion_csv(path: Path, fold: str, completeness: dict[str, float], cv: float) -> Path:
    """A fold's fusion.csv with one video: each model's completeness, accuracy 0.5 mm (the SfM
    mesh 0.1 mm), and the video's scale drift ``cv``."""
    rows = [("video", "depth_scaling_scale_cv", cv), ("video", "frames", 100.0)]
    for model, value in completeness.items():
        accuracy = 0.1 if model == "sfm_reference" else 0.5
        rows += [(model, "completeness", value), (model, "accuracy_mean_mm", accuracy)]
        rows += [(model, "iterations", 100.0)]
    table = pd.DataFrame(rows, columns=["model", "metric", "value"])
    table.insert(0, "video", "v1")
    table.insert(0, "fold", fold)
    table.to_csv(path, index=False)
    return path


def test_fused_models_table_bars_and_means(two_folds, tmp_path):
    fusions = [
        fusion_csv(
            tmp_path / "a.csv",
            "fold_A",
            {"fused_depth_scaling": 0.9, "fused_global": 0.7, "sfm_reference": 0.75},
            0.2,
        ),
        fusion_csv(
            tmp_path / "b.csv",
            "fold_B",
            {"fused_depth_scaling": 0.8, "fused_global": 0.85, "sfm_reference": 0.9},
            0.04,
        ),
    ]
    table = fused_models_table(fusions)
    rows = table.set_index(["fold", "model"])
    assert rows.loc[("fold_A", "fused_depth_scaling"), "depth_scaling_scale_cv"] == 0.2
    assert bool(rows.loc[("fold_A", "fused_depth_scaling"), "completeness_ok"])
    assert not bool(rows.loc[("fold_A", "fused_global"), "completeness_ok"])
    assert bool(rows.loc[("fold_B", "fused_depth_scaling"), "completeness_ok"])  # 0.80 counts
    assert bool(rows.loc[("fold_A", "fused_global"), "accuracy_ok"])
    assert not bool(rows.loc[("fold_A", "fused_global"), "completeness_above_sfm"])
    assert not bool(rows.loc[("fold_B", "fused_depth_scaling"), "completeness_above_sfm"])
    assert pd.isna(rows.loc[("fold_A", "sfm_reference"), "completeness_above_sfm"])
    assert rows.loc[("mean", "fused_depth_scaling"), "completeness"] == pytest.approx(0.85)
    assert rows.loc[("std", "fused_global"), "completeness"] == pytest.approx(
        np.std([0.7, 0.85], ddof=1)
    )
    assert rows.loc[("mean", "sfm_reference"), "accuracy_mean_mm"] == pytest.approx(0.1)
    assert np.isnan(rows.loc[("fold_A", "fused_global"), "tre_mm"])  # absent metric: NaN
    text = markdown_with(two_folds, table)
    assert "[fold_A, v1](../fold_A/fusion/v1/figure.png)" in text
    assert "| fold_B | v1 | fused_depth_scaling | 0.500 |" in text


def test_fused_models_table_without_fusions_keeps_its_columns(two_folds):
    table = fused_models_table([])
    assert table.empty and "completeness_ok" in table
    assert "No fold of the study" in markdown_with(two_folds, table)
