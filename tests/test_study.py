"""The study across folds and methods: Table I, cross-patient bars, paired Wilcoxon, figures."""

from pathlib import Path

import matplotlib.image
import numpy as np
import pandas as pd
import pytest
import trimesh

from endodepth.evaluation.report import QualitativeFiles
from endodepth.evaluation.study import (
    ALL_FOLDS,
    SFM_REFERENCE,
    cross_patient_table,
    ct_per_method_boxplot,
    fused_models_table,
    methods_per_fold_figure,
    methods_per_fold_table,
    paired_wilcoxon,
    qualitative_frames,
    qualitative_rows,
    qualitative_study_figure,
    read_per_frame,
    study_markdown,
    table_1,
    wilcoxon_table,
    wilcoxon_tables,
)
from endodepth.training_data.sparse_video import SparseVideo, save_sparse_video

SCALINGS = {
    "sfm": "depth_scaling",
    "dense_truth": "depth_scaling",
    "sparse_truth": "depth_scaling",
    "ct": "similarity",
}


def frames(fold, method, evaluation, metric, values, video="v1", scaling=None) -> pd.DataFrame:
    """Per-frame rows of one metric: frame i holds values[i]."""
    return pd.DataFrame(
        {
            "fold": fold,
            "method": method,
            "video": video,
            "frame": np.arange(len(values)),
            "evaluation": evaluation,
            "scaling": scaling or SCALINGS[evaluation],
            "metric": metric,
            "value": np.asarray(values, dtype=float),
        }
    )


@pytest.fixture
def two_folds() -> pd.DataFrame:
    """Fold A (2 frames, CT) and fold B (4 frames, no CT) of two methods."""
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


def test_table_1_averages_the_folds_frame_means(two_folds):
    table = table_1(two_folds).set_index("method")
    assert list(table.index) == ["sfl+dcl", "sfl"]
    # Fold means 0.15 and 0.175 (the median-scaling rows of 5.0 are another table).
    assert table.loc["sfl+dcl", "sfm_abs_rel"] == pytest.approx(0.1625)
    assert table.loc["sfl+dcl", "sfm_abs_rel_std"] == pytest.approx(np.std([0.15, 0.175], ddof=1))
    # Fold means 0.79 and 0.875: the mean over folds, not over the six frames (0.8467).
    assert table.loc["sfl+dcl", "sfm_delta_1.25"] == pytest.approx(0.8325)
    assert table.loc["sfl+dcl", "sfm_delta_1.25_std"] == pytest.approx(
        np.std([0.79, 0.875], ddof=1)
    )
    assert table.loc["sfl", "sfm_abs_rel"] == pytest.approx(0.5)
    assert table.loc["sfl+dcl", "sfm_folds"] == 2
    # Only fold A has dense truth and CT: one fold, no spread.
    assert table.loc["sfl+dcl", "dense_truth_abs_rel"] == pytest.approx(0.3)
    assert table.loc["sfl+dcl", "ct_residual_mm"] == pytest.approx(0.4)
    assert table.loc["sfl+dcl", ["dense_truth_folds", "ct_folds"]].tolist() == [1, 1]
    assert np.isnan(table.loc["sfl+dcl", "ct_residual_mm_std"])
    assert np.isnan(table.loc["sfl", "ct_residual_mm"]) and table.loc["sfl", "ct_folds"] == 0


def test_table_1_has_the_sfm_reference_row_at_the_sparse_points_only(two_folds):
    reference = frames("fold_A", SFM_REFERENCE, "sparse_truth", "abs_rel", [0.02, 0.04])
    ours = frames("fold_A", "sfl+dcl", "sparse_truth", "abs_rel", [0.1, 0.2])
    table = table_1(pd.concat([two_folds, ours, reference])).set_index("method")
    assert list(table.index) == ["sfl+dcl", "sfl", SFM_REFERENCE]
    assert table.loc[SFM_REFERENCE, "sparse_truth_abs_rel"] == pytest.approx(0.03)
    assert table.loc["sfl+dcl", "sparse_truth_abs_rel"] == pytest.approx(0.15)
    assert np.isnan(table.loc[SFM_REFERENCE, ["sfm_abs_rel", "dense_truth_abs_rel"]]).all()
    assert table.loc[SFM_REFERENCE, ["sfm_folds", "ct_folds", "sparse_truth_folds"]].tolist() == [
        0,
        0,
        1,
    ]


def test_table_1_scaling_picks_the_rows(two_folds):
    table = table_1(two_folds, scaling="median").set_index("method")
    assert table.loc["sfl+dcl", "sfm_abs_rel"] == pytest.approx(5.0)
    assert table.loc["sfl+dcl", "sfm_folds"] == 1


def test_cross_patient_rows_bars_and_summary(two_folds):
    table = cross_patient_table(two_folds, "sfl+dcl").set_index("fold")
    assert list(table.index) == ["fold_A", "fold_B", "mean", "std", "min", "max"]
    assert table.loc["fold_A", "sfm_abs_rel"] == pytest.approx(0.15)
    # abs_rel <= 0.15 passes at 0.15, fails at 0.175; delta_1.25 >= 0.80 fails at 0.79.
    assert table.loc["fold_A", "sfm_abs_rel_ok"]
    assert not table.loc["fold_B", "sfm_abs_rel_ok"]
    assert not table.loc["fold_A", "sfm_delta_1.25_ok"]
    assert table.loc["fold_B", "sfm_delta_1.25_ok"]
    assert table.loc["fold_A", "ct_residual_mm_median"] == pytest.approx(0.4)
    assert table.loc["fold_A", "ct_tre_mm_mean"] == pytest.approx(2.5)
    assert np.isnan(table.loc["fold_B", "ct_residual_mm_mean"])
    assert table.loc["fold_A", ["sfm_frames", "ct_frames"]].tolist() == [2, 2]
    assert table.loc["fold_B", ["sfm_frames", "ct_frames"]].tolist() == [4, 0]
    assert table.loc["mean", "sfm_delta_1.25"] == pytest.approx(0.8325)
    assert table.loc["min", "sfm_delta_1.25"] == pytest.approx(0.79)
    assert table.loc["max", "sfm_delta_1.25"] == pytest.approx(0.875)
    assert table.loc["std", "sfm_delta_1.25"] == pytest.approx(np.std([0.79, 0.875], ddof=1))
    assert pd.isna(table.loc["mean", "sfm_abs_rel_ok"])


def paired(a: np.ndarray, b: np.ndarray, n_video_1: int = 12) -> pd.DataFrame:
    """Methods a and b on the CT frames of two videos of fold F (same frame numbers in both)."""
    parts = []
    for method, values in (("a", a), ("b", b)):
        parts += [
            frames("fold_F", method, "ct", "residual_mm", values[:n_video_1], video="v1"),
            frames("fold_F", method, "ct", "residual_mm", values[n_video_1:], video="v2"),
        ]
    return pd.concat(parts, ignore_index=True)


def test_wilcoxon_pairs_by_video_and_frame_whatever_the_row_order():
    rng = np.random.default_rng(3)
    a = rng.uniform(0.3, 0.6, 30)
    b = a + rng.uniform(0.05, 0.3, 30)  # b is worse on every frame
    table = paired(a, b)
    result = paired_wilcoxon(table, "fold_F", "a", "b")
    assert result["n"] == 30
    assert result["p_value"] < 0.01
    assert result["mean_difference"] == pytest.approx(np.mean(a - b))
    assert result["median_a"] == pytest.approx(np.median(a))
    shuffled = table.sample(frac=1.0, random_state=7)
    assert paired_wilcoxon(shuffled, "fold_F", "a", "b") == result
    # Paired by row order instead, the differences would change: the test must not do that.
    b_rows = shuffled[shuffled["method"] == "b"]
    assert not np.allclose(a, b_rows["value"].to_numpy())


def test_wilcoxon_keeps_only_frames_of_both_methods():
    a, b = np.linspace(0.3, 0.6, 30), np.linspace(0.4, 0.9, 30)
    table = paired(a, b)
    table = table.drop(table.index[(table["method"] == "b") & (table["frame"] == 0)])
    result = paired_wilcoxon(table, "fold_F", "a", "b")
    assert result["n"] == 28  # frame 0 of v1 and of v2 is gone for b
    pairs = np.ones(30, bool)
    pairs[[0, 12]] = False
    assert result["mean_difference"] == pytest.approx(np.mean(a[pairs] - b[pairs]))


def test_wilcoxon_same_distribution_is_not_significant():
    rng = np.random.default_rng(11)
    a, b = rng.normal(0.5, 0.1, 30), rng.normal(0.5, 0.1, 30)
    assert paired_wilcoxon(paired(a, b), "fold_F", "a", "b")["p_value"] >= 0.05


def test_bootstrap_interval_holds_the_true_shift():
    rng = np.random.default_rng(5)
    a = rng.uniform(0.3, 0.6, 30)
    b = a + 0.2 + rng.normal(0.0, 0.05, 30)
    result = paired_wilcoxon(paired(a, b), "fold_F", "a", "b")
    assert result["ci_low"] < -0.2 < result["ci_high"]
    assert result["ci_high"] - result["ci_low"] < 0.08  # about 4 standard errors of 0.05/sqrt(30)
    again = paired_wilcoxon(paired(a, b), "fold_F", "a", "b")
    assert (again["ci_low"], again["ci_high"]) == (result["ci_low"], result["ci_high"])


def test_wilcoxon_with_under_two_pairs_or_no_ct_gives_nan(two_folds):
    one = paired(np.array([0.4]), np.array([0.5]), n_video_1=1)
    result = paired_wilcoxon(one, "fold_F", "a", "b")
    assert result["n"] == 1 and np.isnan(result["p_value"]) and np.isnan(result["ci_low"])
    tests = wilcoxon_table(two_folds, "fold_B", ["sfl+dcl", "sfl"]).set_index("evaluation")
    assert tests.loc["ct", "n"] == 0 and np.isnan(tests.loc["ct", "p_value"])
    assert tests.loc["sfm", "n"] == 4
    assert tests.loc["sfm", "mean_difference"] == pytest.approx(0.175 - 0.6)


def test_wilcoxon_tables_test_each_fold_then_all_folds_together(two_folds):
    tests = wilcoxon_tables(two_folds, ["fold_A", "fold_B"], ["sfl+dcl", "sfl"])
    sfm = tests[tests["evaluation"] == "sfm"].set_index("fold")
    assert list(sfm.index) == ["fold_A", "fold_B", ALL_FOLDS]
    for fold in ("fold_A", "fold_B"):
        alone = wilcoxon_table(two_folds, fold, ["sfl+dcl", "sfl"])
        pd.testing.assert_series_equal(
            sfm.loc[fold], alone[alone["evaluation"] == "sfm"].set_index("fold").loc[fold]
        )
    assert sfm.loc[ALL_FOLDS, "n"] == 6  # 2 + 4 frames, each paired within its fold
    differences = [0.15 - 0.4] * 2 + [0.2 - 0.6, 0.2 - 0.6, 0.1 - 0.6, 0.2 - 0.6]
    assert sfm.loc[ALL_FOLDS, "mean_difference"] == pytest.approx(np.mean(differences))
    ct = tests[tests["evaluation"] == "ct"].set_index("fold")
    assert ct.loc[ALL_FOLDS, "n"] == 0  # sfl has no CT rows in any fold


def test_wilcoxon_table_orders_pairs_by_the_methods():
    table = pd.concat(
        [paired(np.full(3, 0.1), np.full(3, 0.2)).replace({"a": "m1", "b": "m2"})]
        + [frames("fold_F", "m3", "ct", "residual_mm", np.full(3, 0.3))],
        ignore_index=True,
    )
    tests = wilcoxon_table(table, "fold_F", ["m1", "m2", "m3"])
    ct = tests[tests["evaluation"] == "ct"]
    assert list(zip(ct["method_a"], ct["method_b"], strict=True)) == [
        ("m1", "m2"),
        ("m1", "m3"),
        ("m2", "m3"),
    ]


def test_methods_per_fold_rows_and_ratio(two_folds):
    table = methods_per_fold_table(two_folds).set_index(["fold", "method"])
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


def test_methods_per_fold_figure_draws_a_fold_without_ct(two_folds, tmp_path):
    methods_per_fold_figure(methods_per_fold_table(two_folds), tmp_path / "m.png")
    image = read_png(tmp_path / "m.png")
    assert image.shape[1] > image.shape[0]  # two panels side by side


def test_read_per_frame_labels_and_checks(tmp_path):
    table = frames("fold_A", "sfl", "sfm", "abs_rel", [0.1]).drop(columns=["method"])
    table.to_parquet(tmp_path / "t.parquet")
    read = read_per_frame(tmp_path / "t.parquet", "fold_A", "sfl")
    assert list(read.columns[:2]) == ["fold", "method"] and read["method"].tolist() == ["sfl"]
    with pytest.raises(ValueError, match="fold"):
        read_per_frame(tmp_path / "t.parquet", "fold_B", "sfl")


def read_png(path: Path) -> np.ndarray:
    assert path.stat().st_size > 0
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and min(image.shape[:2]) > 50
    assert image[..., :3].std() > 0  # something is drawn
    return image


def test_fig_4b_and_markdown_without_ct_in_one_fold(two_folds, tmp_path):
    tests = wilcoxon_table(two_folds, "fold_A", ["sfl+dcl", "sfl"])
    ct_per_method_boxplot(two_folds, "fold_A", ["sfl+dcl", "sfl"], tests, tmp_path / "a.png")
    read_png(tmp_path / "a.png")
    ct_per_method_boxplot(two_folds, "fold_B", ["sfl+dcl", "sfl"], tests, tmp_path / "b.png")
    read_png(tmp_path / "b.png")
    table, cross = table_1(two_folds), cross_patient_table(two_folds)
    per_fold = methods_per_fold_table(two_folds)
    text = study_markdown(table, cross, tests, per_fold, {"Fig. 4b": "a.png"})
    paper = table.iloc[0]
    abs_rel = f"{paper['sfm_abs_rel']:.3f} ± {paper['sfm_abs_rel_std']:.3f}"
    delta = f"{paper['sfm_delta_1.25']:.3f} ± {paper['sfm_delta_1.25_std']:.3f}"
    assert f"| sfl+dcl | {abs_rel} | {delta} |" in text
    assert "| sfl | 0.500 ± 0.141 |" in text
    assert (
        "| fold_A | 0.150 | 0.790 | 0.300 | 0.400 | 0.400 | 2.500 | 2 | 2 | True | False |" in text
    )
    assert "![Fig. 4b](a.png)" in text
    assert "| fold_B | sfl | 0.600 | – | – | – | 0.292 |" in text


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


def test_a_study_of_one_method_has_an_empty_test_table_and_still_draws_fig_4b(two_folds, tmp_path):
    one = two_folds[two_folds["method"] == "sfl+dcl"]
    tests = wilcoxon_table(one, "fold_A", ["sfl+dcl"])
    assert tests.empty and "p_value" in tests
    ct_per_method_boxplot(one, "fold_A", ["sfl+dcl"], tests, tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000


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
    text = study_markdown(
        table_1(two_folds),
        cross_patient_table(two_folds),
        wilcoxon_table(two_folds, "fold_B", ["sfl+dcl", "sfl"]),
        methods_per_fold_table(two_folds),
        {},
        fused=table,
    )
    assert "[fold_A, v1](../fold_A/fusion/v1/figure.png)" in text
    assert "| fold_B | v1 | fused_depth_scaling | 0.500 |" in text


def test_fused_models_table_without_fusions_keeps_its_columns(two_folds):
    table = fused_models_table([])
    assert table.empty and "completeness_ok" in table
    assert "No fold of the study" in study_markdown(
        table_1(two_folds),
        cross_patient_table(two_folds),
        wilcoxon_table(two_folds, "fold_B", ["sfl+dcl", "sfl"]),
        methods_per_fold_table(two_folds),
        {},
        fused=table,
    )
