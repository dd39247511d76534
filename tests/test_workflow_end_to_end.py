"""End-to-end: the whole chain on a tiny synthetic config, from `synthesize` to `report`.

Real components throughout (Open3D rendering, OpenCV calibration, pycolmap SfM, torch training,
IMLOP registration). Checks eval.csv's contract, that a second run has nothing to do, that a
changed evaluation parameter reruns only the evaluation it belongs to, and the study of two
methods on the fold (a third method added reruns only its own jobs).
"""

import re
import subprocess
from pathlib import Path

import pandas as pd
import pytest
import yaml
from workflow_runner import REPOSITORY, snakemake

SUBJECTS = {"p1": "train", "p2": "train", "p3": "test", "c1": "validation"}

pytestmark = pytest.mark.slow


def tiny_config() -> dict:
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    config["folds"] = {"test": ["p3"], "validation": ["c1"]}
    config["synthetic"] |= {"frames": 40, "landmark_frames": 3, "calibration_frames": 30}
    config["sparse_data"] |= {"height": 64, "width": 96}
    config["model"] |= {"first_channels": 16, "down_layers": [1] * 5, "up_layers": [1] * 5}
    config["model"]["bottleneck_layers"] = 1
    config["training"] |= {"epochs": 2, "pairs_per_epoch": 16, "validation_pairs": 8}
    config["training"] |= {"lambda_2_switch_epoch": 1, "num_workers": 1}
    config["evaluation"]["ct"]["n_points"] = 500
    config["study"] = {"folds": ["p3"], "methods": ["sfl+dcl", "photometric-ssim"]}
    config["study"] |= {"figure_fold": "p3", "scaling": "depth_scaling"}
    return config


def sheet() -> str:
    columns = ["video", "patient", "camera", "video_file", "ct_surface", "landmarks", "truth"]
    lines = ["\t".join(columns)]
    for subject in SUBJECTS:
        folder = f"results/synthetic/{subject}"
        files = ["video.mp4", "ct_surface.ply", "landmarks.csv", "truth"]
        lines.append(
            "\t".join([subject, subject, f"scope_{subject}"] + [f"{folder}/{f}" for f in files])
        )
    return "\n".join(lines) + "\n"


def camera_sheet() -> str:
    lines = ["camera\tcalibration\tboard_columns\tboard_rows\tsquare_mm"]
    for subject in SUBJECTS:
        calibration = f"results/synthetic/{subject}/calibration.mp4"
        lines.append(f"scope_{subject}\t{calibration}\t9\t6\t2.0")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("end_to_end")
    (root / "config").mkdir()
    (root / "workflow").symlink_to(REPOSITORY / "workflow")
    config = tiny_config() | {"videos": "config/videos.tsv"}
    (root / "config/config.yaml").write_text(yaml.safe_dump(config))
    (root / "config/videos.tsv").write_text(sheet())
    (root / "config/cameras.tsv").write_text(camera_sheet())
    result = snakemake(root, "results/fold_p3/eval.csv", "results/report/report.md")
    assert result.returncode == 0, result.stderr[-4000:]
    return root


def scheduled_jobs(dry_run: subprocess.CompletedProcess) -> set[str]:
    """Rule names in the job-stats table of a dry run."""
    table = dry_run.stdout.split("Job stats:")[-1].split("Reasons:")[0]
    return {m.group(1) for m in re.finditer(r"^(\w+)\s+\d+$", table, re.MULTILINE)} - {"total"}


def test_eval_table_contract(workdir):
    summary = pd.read_csv(workdir / "results/fold_p3/eval.csv")
    expected = ["fold", "method", "evaluation", "scaling", "metric", "mean", "std", "median", "n"]
    assert list(summary.columns) == expected
    assert set(summary["evaluation"]) == {"sfm", "dense_truth", "sparse_truth", "ct"}
    assert set(summary["fold"]) == {"fold_p3"}
    metrics = set(summary["metric"])
    assert {"abs_rel", "delta_1.25", "delta_1.5625", "delta_1.953125", "residual_mm"} <= metrics
    assert {"rmse_mm", "tre_mm"} <= metrics
    sfm = summary[(summary["evaluation"] == "sfm") & (summary["metric"] == "abs_rel")]
    assert sfm["n"].min() > 20 and sfm["mean"].between(0, 10).all()
    residual = summary[summary["metric"] == "residual_mm"]
    assert residual["n"].item() >= 2 and 0 < residual["mean"].item() < 10
    per_frame = pd.read_parquet(workdir / "results/fold_p3/eval_per_frame.parquet")
    assert {"fold", "video", "frame", "evaluation", "scaling", "metric", "value"} <= set(per_frame)


def test_report_and_logs(workdir):
    report = workdir / "results/report"
    for name in ["report.md", "ct_residuals.png", "qualitative.png", "training_curves.png"]:
        assert (report / name).stat().st_size > 0
    assert "abs_rel" in (report / "report.md").read_text()
    assert (workdir / "logs/train/p3.log").is_file()
    assert (workdir / "benchmarks/sfm/p3.tsv").is_file()


def test_second_run_has_nothing_to_do(workdir):
    dry = snakemake(workdir, "-n", "results/fold_p3/eval.csv", "results/report/report.md")
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert "Nothing to be done" in dry.stdout + dry.stderr


def test_changed_evaluation_parameter_reruns_only_that_evaluation(workdir):
    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["evaluation"]["ct"]["n_points"] = 400
    changed = workdir / "config/changed.yaml"
    changed.write_text(yaml.safe_dump(config))
    targets = ["results/fold_p3/eval.csv", "results/report/report.md"]
    dry = snakemake(workdir, *targets, "-n", "--configfile", str(changed))
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert scheduled_jobs(dry) == {"evaluate_ct", "evaluate", "report"}


def test_study_of_two_methods_trains_only_the_new_method_and_adds_a_third_alone(workdir):
    dry = snakemake(workdir, "-n", "study")
    assert dry.returncode == 0, dry.stderr[-2000:]
    jobs = {"train", "predict", "evaluate_sfm", "evaluate_dense_truth", "evaluate_ct", "evaluate"}
    assert scheduled_jobs(dry) == jobs | {"study", "evaluate_sfm_reference"}
    assert dry.stdout.count("rule train:") == 1  # the paper's method was trained by the fixture
    result = snakemake(workdir, "study")
    assert result.returncode == 0, result.stderr[-4000:]
    study = workdir / "results/study"
    table = pd.read_csv(study / "table_1.csv").set_index("method")
    assert list(table.index) == ["sfl+dcl", "photometric-ssim", "sfm"]
    assert table["sfm_abs_rel"].notna().tolist() == [True, True, False]
    assert table["sparse_truth_abs_rel"].between(0, 1).all()
    wilcoxon = pd.read_csv(study / "wilcoxon.csv")
    assert {"method_a", "method_b", "p_value", "ci_low", "ci_high"} <= set(wilcoxon)
    for name in ["fig_4a_ct_per_patient.png", "fig_4b_ct_per_method.png", "fig_3_qualitative.png"]:
        assert (study / name).stat().st_size > 1000
    per_fold = pd.read_csv(study / "methods_per_fold.csv")
    assert list(per_fold["method"]) == ["sfl+dcl", "photometric-ssim"]
    assert per_fold["sfm_abs_rel_ratio"].iloc[0] == 1.0
    fused = pd.read_csv(study / "fusion.csv")  # the fixture's report fused fold p3 already
    assert set(fused["model"]) == {"fused_global", "fused_depth_scaling", "sfm_reference"}
    assert fused.loc[fused["fold"] == "fold_p3", "completeness"].between(0, 1).all()
    assert "../fold_p3/fusion/p3/figure.png" in (study / "study.md").read_text()
    curves = pd.read_csv(workdir / "results/fold_p3/photometric-ssim/training_curves.csv")
    assert {"val_photometric", "val_smoothness"} <= set(curves)
    again = snakemake(workdir, "-n", "study")
    assert "Nothing to be done" in again.stdout + again.stderr

    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["study"]["methods"].append("sfl")
    added = workdir / "config/added.yaml"
    added.write_text(yaml.safe_dump(config))
    dry = snakemake(workdir, "-n", "study", "--configfile", str(added))
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert scheduled_jobs(dry) == jobs | {"study"}
    trained = re.findall(r"output: (results/fold_p3\S*)/model.pt", dry.stdout)
    assert trained == ["results/fold_p3/sfl"]


def test_an_unknown_study_method_is_named_with_the_known_ones(workdir):
    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["study"]["methods"] = ["sfl+dcl", "monodepth"]
    wrong = workdir / "config/wrong.yaml"
    wrong.write_text(yaml.safe_dump(config))
    dry = snakemake(workdir, "-n", "study", "--configfile", str(wrong))
    assert dry.returncode != 0
    output = dry.stdout + dry.stderr
    assert "config study.methods: ['monodepth'] not defined" in output
    assert "photometric-l1" in output
