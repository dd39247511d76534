"""End-to-end: the test configuration ``.test/`` (three synthetic subjects, a few training
steps), from `synthesize` to `report`, run as its users run it: ``snakemake --cores 2 --directory
.test`` from the repository root (on a copy of ``.test/``, so that no run sees another's results).

Real components throughout (Open3D rendering, OpenCV calibration, pycolmap SfM, torch training,
IMLOP registration). Checks eval.csv's contract, the report of the fold, that a second run has
nothing to do, that a changed evaluation parameter reruns only the evaluation it belongs to, and
the study of two methods, one with two seeds, in its own folder (a third method added reruns only
its own jobs).
"""

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest
import yaml
from workflow_runner import REPOSITORY, snakemake

pytestmark = pytest.mark.slow

GENERATED = ["results", "logs", "benchmarks", ".snakemake"]
"""What a run writes into the folder it runs in (left out of the copy of ``.test/``)."""


def snakemake_from_the_repository(workdir: Path, *arguments: str) -> subprocess.CompletedProcess:
    """``snakemake --cores 2 --directory WORKDIR ARGUMENTS`` from the repository root, as the
    README and .test/config/config.yaml say: Snakemake finds workflow/Snakefile and
    profiles/default there, and WORKDIR/config/config.yaml by itself."""
    command = [sys.executable, "-m", "snakemake", "--cores", "2", "--directory", str(workdir)]
    return subprocess.run(
        [*command, *arguments], capture_output=True, text=True, cwd=REPOSITORY, timeout=1800
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("end_to_end") / ".test"
    shutil.copytree(REPOSITORY / ".test", root, ignore=shutil.ignore_patterns(*GENERATED))
    result = snakemake_from_the_repository(root)
    assert result.returncode == 0, result.stderr[-4000:]
    return root


def write_config(path: Path, config: dict) -> None:
    """``config`` as YAML in the order of its keys: Snakemake compares a rule's params in order,
    so a section with its keys sorted would count as changed params."""
    path.write_text(yaml.safe_dump(config, sort_keys=False))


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


def report_files(archive: Path) -> dict[str, bytes]:
    """The results in a ``snakemake --report X.zip`` archive (``report/data/raw/ID/NAME``), by
    name."""
    with zipfile.ZipFile(archive) as zipped:
        return {
            Path(name).name: zipped.read(name)
            for name in zipped.namelist()
            if name.startswith("report/data/raw/") and not name.endswith("/")
        }


def test_the_report_of_the_fold_holds_its_tables_and_figures(workdir, tmp_path):
    """The README's report command, after the main job (the fold's eval.csv), as a zip archive
    whose files can be read: the fold's table (CSV, and HTML, which the report shows) and
    training curves (figure and CSV). The HTML report embeds the same."""
    fold = workdir / "results/fold_p3"
    archive = tmp_path / "report.zip"
    result = snakemake_from_the_repository(
        workdir, "--report", str(archive), "results/fold_p3/eval.csv"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    files = report_files(archive)
    fold_files = {"eval.csv", "eval.html", "training_curves.csv", "training_curves.png"}
    assert set(files) == fold_files
    for name, content in files.items():
        assert content == (fold / name).read_bytes(), name
    html = tmp_path / "report.html"
    result = snakemake_from_the_repository(
        workdir, "--report", str(html), "results/fold_p3/eval.csv"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    text = html.read_text()
    assert all(name in text for name in fold_files) and "fold_p3" in text


def test_the_report_of_the_default_target_adds_the_reports_tables_and_figures(workdir, tmp_path):
    archive = tmp_path / "report.zip"
    result = snakemake_from_the_repository(workdir, "--report", str(archive))
    assert result.returncode == 0, result.stderr[-3000:]
    files = report_files(archive)
    report = ["report.md", "ct_residuals.png", "qualitative.png", "training_curves.png"]
    assert {"eval.csv", "eval.html", "training_curves.csv", *report} <= set(files)
    assert files["report.md"] == (workdir / "results/report/report.md").read_bytes()


def test_second_run_has_nothing_to_do(workdir):
    dry = snakemake_from_the_repository(workdir, "-n")
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert "Nothing to be done" in dry.stdout + dry.stderr


def test_changed_evaluation_parameter_reruns_only_that_evaluation(workdir):
    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["evaluation"]["ct"]["n_points"] = 400
    changed = workdir / "config/changed.yaml"
    write_config(changed, config)
    targets = ["results/fold_p3/eval.csv", "results/report/report.md"]
    dry = snakemake(workdir, *targets, "-n", "--configfile", str(changed))
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert scheduled_jobs(dry) == {"evaluate_ct", "evaluate", "report"}


def test_study_trains_its_own_runs_on_one_thread_and_adds_a_method_alone(workdir):
    """The study of .test (sfl+dcl with 2 seeds, photometric-ssim) trains its own three runs
    under results/study/, each on study.train_threads (1) thread, scores them at the level of
    the run, and a method added later trains only that method's run."""
    dry = snakemake(workdir, "-n", "study")
    assert dry.returncode == 0, dry.stderr[-2000:]
    jobs = {"train", "predict", "evaluate_sfm", "evaluate_dense_truth", "evaluate_ct", "evaluate"}
    assert scheduled_jobs(dry) == jobs | {"fuse", "fusion", "study", "evaluate_sfm_reference"}
    trained = re.findall(r"output: (results/\S*)/model.pt", dry.stdout)
    assert sorted(trained) == [
        "results/study/fold_p3",
        "results/study/fold_p3/photometric-ssim",
        "results/study/fold_p3/seed1",
    ]
    result = snakemake(workdir, "study")
    assert result.returncode == 0, result.stderr[-4000:]
    for log in ["study/p3", "study/p3/seed1", "study/p3/photometric-ssim"]:
        assert "(1 threads for the job)" in (workdir / f"logs/train/{log}.log").read_text()
    seeds = [
        pd.read_csv(workdir / f"results/study/fold_p3{part}/training_curves.csv")
        for part in ["", "/seed1"]
    ]
    assert not seeds[0]["train_loss"].equals(seeds[1]["train_loss"])  # another seed, another run
    study = workdir / "results/study"
    runs = pd.read_csv(study / "runs.csv")
    assert list(zip(runs["method"], runs["seed"], strict=True)) == [
        ("sfl+dcl", 0),
        ("sfl+dcl", 1),
        ("photometric-ssim", 0),
        ("sfm", 0),
    ]
    table = pd.read_csv(study / "table_1.csv").set_index("method")
    assert list(table.index) == ["sfl+dcl", "photometric-ssim", "sfm"]
    assert table["sfm_abs_rel"].notna().tolist() == [True, True, False]
    paper = runs[runs["method"] == "sfl+dcl"]
    assert table.loc["sfl+dcl", "sfm_abs_rel"] == pytest.approx(paper["sfm_abs_rel"].mean())
    assert table.loc["sfl+dcl", "seeds"] == 2 and table["sparse_truth_abs_rel"].between(0, 1).all()
    comparisons = pd.read_csv(study / "comparisons.csv")
    assert {"a", "b", "metric", "test", "estimate", "low", "high", "p_value", "p_holm"} <= set(
        comparisons
    )
    assert set(comparisons["metric"]) == {"sfm_abs_rel", "dense_truth_abs_rel", "ct_residual_mm"}
    figures = ["fig_runs.png", "fig_4a_ct_per_patient.png", "fig_4b_ct_per_method.png"]
    for name in [*figures, "fig_3_qualitative.png"]:
        assert (study / name).stat().st_size > 1000
    per_fold = pd.read_csv(study / "methods_per_fold.csv")
    assert list(per_fold["method"]) == ["sfl+dcl", "photometric-ssim"]
    assert per_fold["sfm_abs_rel_ratio"].iloc[0] == 1.0 and per_fold["seeds"].tolist() == [2, 1]
    fused = pd.read_csv(study / "fusion.csv")
    assert set(fused["model"]) == {"fused_global", "fused_depth_scaling", "sfm_reference"}
    assert fused.loc[fused["fold"] == "fold_p3", "completeness"].between(0, 1).all()
    assert "../fold_p3/fusion/p3/figure.png" in (study / "study.md").read_text()
    curves = pd.read_csv(study / "fold_p3/photometric-ssim/training_curves.csv")
    assert {"val_photometric", "val_smoothness"} <= set(curves)
    again = snakemake(workdir, "-n", "study")
    assert "Nothing to be done" in again.stdout + again.stderr

    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["study"]["methods"].append("sfl")
    added = workdir / "config/added.yaml"
    write_config(added, config)
    dry = snakemake(workdir, "-n", "study", "--configfile", str(added))
    assert dry.returncode == 0, dry.stderr[-2000:]
    assert scheduled_jobs(dry) == jobs | {"study"}
    trained = re.findall(r"output: (results/\S*)/model.pt", dry.stdout)
    assert trained == ["results/study/fold_p3/sfl"]


def test_an_unknown_study_method_is_named_with_the_known_ones(workdir):
    config = yaml.safe_load((workdir / "config/config.yaml").read_text())
    config["study"]["methods"] = ["sfl+dcl", "monodepth"]
    wrong = workdir / "config/wrong.yaml"
    write_config(wrong, config)
    dry = snakemake(workdir, "-n", "study", "--configfile", str(wrong))
    assert dry.returncode != 0
    output = dry.stdout + dry.stderr
    assert "config study.methods: ['monodepth'] not defined" in output
    assert "photometric-l1" in output
