"""Result report across folds: the paper's tables for our data and the figures beside them.

Tables (Markdown): Table I (SfM-based evaluation), the dense-truth and CT evaluations, and the
training-data statistics (calibration, SfM quality, sparse data); and one fold's ``eval.csv`` as
an HTML page (:func:`summary_html`, shown by ``snakemake --report``). Figures (PNG): box plots of
the CT residual errors per fold (as the paper's Fig. 4), a qualitative figure (frame | predicted
depth | true depth | registered cloud over the CT surface), and the training curves.
Every number comes from a file of the pipeline, named in the report's captions.

The qualitative figure shows, per fold, one frame of the first test video: the first frame of
the CT evaluation where the video has one (with the prediction scaled by that frame's IMLOP
scale, and the CT vertices around the registered cloud), otherwise the middle frame (with the
prediction's own scale).
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import trimesh  # noqa: E402

from endodepth.evaluation.ct import read_first_registered_cloud  # noqa: E402
from endodepth.evaluation.fold import load_truth_on_grid  # noqa: E402
from endodepth.evaluation.fusion import fused_models_wide, read_fold_fusions  # noqa: E402
from endodepth.evaluation.prediction import load_predictions  # noqa: E402
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video  # noqa: E402

__all__ = [
    "FoldFiles",
    "QualitativeFiles",
    "QualitativeRow",
    "ct_residual_boxplot",
    "ct_scale",
    "fusion_table",
    "metrics_tables",
    "qualitative_figure",
    "qualitative_row",
    "report_markdown",
    "residual_boxplot",
    "surface_near",
    "training_curves_figure",
    "training_data_tables",
]


@dataclass(frozen=True)
class FoldFiles:
    """The files of one fold that the report reads."""

    name: str
    summary: Path
    per_frame: Path
    curves: Path


@dataclass(frozen=True)
class QualitativeFiles:
    """The files of the video that the qualitative figure shows for one fold.

    ``ct_clouds`` (``write_registered_clouds``) and ``ct_surface`` exist for a video with a CT
    evaluation, ``truth`` for one with a dense truth.
    """

    predictions: Path
    sparse: Path
    per_frame: Path
    ct_clouds: Path | None = None
    ct_surface: Path | None = None
    truth: Path | None = None


@dataclass(frozen=True)
class QualitativeRow:
    """One row of the qualitative figure: ``image (H, W, 3)``, ``depth (H, W)`` (the scaled
    prediction, mm), ``true_depth (H, W)`` or None, ``mask (H, W)``, ``registered (P, 3)`` CT mm
    or None and ``surface (V, 3)`` CT vertices near the registered cloud or None."""

    title: str
    image: np.ndarray
    depth: np.ndarray
    true_depth: np.ndarray | None
    mask: np.ndarray
    registered: np.ndarray | None
    surface: np.ndarray | None


def ct_scale(per_frame: pd.DataFrame, frame: int) -> float:
    """The scale of the IMLOP similarity of ``frame`` in a fold's per-frame table."""
    ct = per_frame[(per_frame["evaluation"] == "ct") & (per_frame["frame"] == frame)]
    return float(ct.loc[ct["metric"] == "scale", "value"].iloc[0])


def surface_near(
    vertices: np.ndarray, cloud: np.ndarray, margin_mm: float = 2.0, max_points: int = 20000
) -> np.ndarray:
    """The ``vertices: (V, 3)`` inside the bounding box of ``cloud: (P, 3)`` grown by
    ``margin_mm``, thinned to every k-th so that about ``max_points`` remain."""
    low, high = cloud.min(0) - margin_mm, cloud.max(0) + margin_mm
    near = vertices[np.all((vertices > low) & (vertices < high), axis=1)]
    return near[:: max(1, len(near) // max_points)]


def qualitative_row(video_name: str, files: QualitativeFiles) -> QualitativeRow:
    """The qualitative row of one fold (frame choice in the module docstring)."""
    predictions = load_predictions(files.predictions)
    video = load_sparse_video(files.sparse)
    j, registered, surface = len(video) // 2, None, None
    first = read_first_registered_cloud(files.ct_clouds) if files.ct_clouds else None
    if first is None:
        scale = float(predictions["scale"][j])
    else:
        frame, registered = first
        j = int(np.flatnonzero(video.frame_index == frame)[0])
        scale = ct_scale(pd.read_parquet(files.per_frame), frame)
        surface = surface_near(np.asarray(trimesh.load_mesh(files.ct_surface).vertices), registered)
    true_depth = None
    if files.truth is not None:
        grid = load_sparse_grid(files.sparse)
        true_depth = load_truth_on_grid(files.truth, grid, video.frame_index[j : j + 1])[0][0]
    return QualitativeRow(
        title=f"{video_name} frame {video.frame_index[j]}",
        image=video.images[j],
        depth=scale * predictions["depth"][j],
        true_depth=true_depth,
        mask=video.mask,
        registered=registered,
        surface=surface,
    )


def _markdown(table: pd.DataFrame, digits: int = 3) -> str:
    header = "| " + " | ".join(map(str, table.columns)) + " |"
    rule = "| " + " | ".join("---" for _ in table.columns) + " |"
    lines = [header, rule]
    for row in table.itertuples(index=False):
        cells = [f"{v:.{digits}f}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _mean_std(summary: pd.DataFrame) -> pd.Series:
    return summary.apply(lambda r: f"{r['mean']:.3f} ± {r['std']:.3f}", axis=1)


def metrics_tables(folds: list[FoldFiles]) -> str:
    """Markdown tables of every fold's eval.csv: one table per evaluation and scaling."""
    summary = pd.concat([pd.read_csv(f.summary) for f in folds], ignore_index=True)
    summary = summary[summary["metric"] != "n_valid"]
    parts = []
    for (evaluation, scaling), block in summary.groupby(["evaluation", "scaling"], sort=False):
        block = block.assign(value=_mean_std(block))
        wide = block.pivot_table(
            index=["fold", "method"], columns="metric", values="value", aggfunc="first"
        )
        frames = block.groupby(["fold", "method"])["n"].max().rename("frames")
        wide = wide.join(frames).reset_index()
        parts.append(f"### {evaluation}, scaling: {scaling}\n\n{_markdown(wide)}")
    return "\n\n".join(parts)


SUMMARY_STYLE = (
    "body{font-family:sans-serif;margin:1em}table{border-collapse:collapse;margin-bottom:1.5em}"
    "th,td{border:1px solid #ccc;padding:2px 8px;text-align:right}th:first-child,"
    "td:first-child{text-align:left}"
)


def summary_html(summary: pd.DataFrame) -> str:
    """One fold's ``eval.csv`` (``summary``: columns fold, method, evaluation, scaling, metric,
    mean, std, median, n) as an HTML page: a heading with the fold and method, then one table
    per evaluation and scaling, a row per metric, in the order of ``summary``."""
    folds = ", ".join(f"{f} ({m})" for f, m in summary[["fold", "method"]].drop_duplicates().values)
    parts = [f"<h2>Evaluation of {html.escape(folds)}</h2>"]
    for (evaluation, scaling), block in summary.groupby(["evaluation", "scaling"], sort=False):
        table = block[["metric", "mean", "std", "median", "n"]]
        parts.append(f"<h3>{html.escape(f'{evaluation}, scaling: {scaling}')}</h3>")
        parts.append(table.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0))
    return (
        f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(folds)}</title>'
        f"<style>{SUMMARY_STYLE}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>\n"
    )


FUSION_COLUMNS = {
    "accuracy_mean_mm": "accuracy mean mm",
    "accuracy_p95_mm": "accuracy p95 mm",
    "completeness": "completeness",
    "true_accuracy_mean_mm": "at true pose: accuracy mean mm",
    "true_completeness": "at true pose: completeness",
}


def fusion_table(folds: list[FoldFiles], fusions: list[Path]) -> str:
    """Markdown table of the fused models (``fusion.csv`` of each fold, docs/evaluation.md,
    section 7) beside the per-frame CT residual of the same fold (``eval.csv``)."""
    summary = pd.concat([pd.read_csv(f.summary) for f in folds], ignore_index=True)
    per_frame = summary[(summary["evaluation"] == "ct") & (summary["metric"] == "residual_mm")]
    residual = per_frame.set_index("fold")["mean"].rename("per-frame CT residual mm")
    wide = fused_models_wide(read_fold_fusions(fusions), list(FUSION_COLUMNS))
    wide = wide[[c for c in FUSION_COLUMNS if c in wide]].rename(columns=FUSION_COLUMNS)
    table = wide.reset_index().join(residual, on="fold")
    return _markdown(table)


def training_data_tables(
    calibrations: list[Path], sfm_quality: list[Path], sparse_stats: list[Path]
) -> str:
    """Markdown tables of the calibration, SfM quality (chosen model; its ``problems`` are the
    warning of ``sfm.on_quality_failure: warn``; the SfM segments kept and their frames; a link
    to the video's SfM figure) and sparse data."""
    calibration_rows = []
    for path in calibrations:
        data = json.loads(path.read_text())
        calibration_rows.append(
            {"camera": path.parent.name}
            | {k: data[k] for k in ("rms_px", "views_used", "boards_found") if k in data}
        )
    quality = []
    for path in sfm_quality:
        table = pd.read_csv(path, sep="\t", keep_default_na=False)
        chosen = table[table["chosen"].astype(bool)] if "chosen" in table else table.tail(1)
        video = path.parent.name
        figure = f"[figure](../videos/{video}/sfm_figure.png)"
        kept = table[table["segment"] >= 0] if "segment" in table else chosen
        chosen = chosen.assign(segments=len(kept), segment_frames=int(kept["registered"].sum()))
        quality.append(chosen.assign(video=video, figure=figure))
    stats = [pd.read_csv(p, sep="\t").assign(video=p.parent.name) for p in sparse_stats]
    sections = [
        ("Calibration (results/cameras/*/calibration.json)", pd.DataFrame(calibration_rows)),
        ("SfM quality, chosen model (results/videos/*/sfm_quality.tsv)", pd.concat(quality)),
        ("Sparse data (results/videos/*/sparse_stats.tsv)", pd.concat(stats)),
    ]
    return "\n\n".join(
        f"### {title}\n\n{_markdown(_video_first(table))}" for title, table in sections
    )


def _video_first(table: pd.DataFrame) -> pd.DataFrame:
    first = [c for c in ("camera", "video") if c in table]
    return table[first + [c for c in table.columns if c not in first]]


def ct_residual_boxplot(folds: list[FoldFiles], path: Path) -> None:
    """Box plot of the per-frame CT residual errors (mm) per fold, as the paper's Fig. 4a."""
    labels, values = [], []
    for fold in folds:
        frames = pd.read_parquet(fold.per_frame)
        residuals = frames[(frames["evaluation"] == "ct") & (frames["metric"] == "residual_mm")]
        if len(residuals):
            labels.append(fold.name.removeprefix("fold_"))
            values.append(residuals["value"].to_numpy())
    residual_boxplot(values, labels, "test patient", "CT-based evaluation", path)


def residual_boxplot(
    values: list[np.ndarray],
    labels: list[str],
    xlabel: str,
    title: str,
    path: Path,
    box_width: float = 1.2,
) -> None:
    """Box plots of CT residual errors (mm), one per entry of ``values``, as the paper's Fig. 4."""
    figure, axis = plt.subplots(figsize=(1.5 + box_width * max(len(values), 1), 4))
    if values:
        axis.boxplot(values, tick_labels=labels)
    axis.set_xlabel(xlabel)
    axis.set_ylabel("residual error (mm)")
    axis.set_title(title)
    axis.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def training_curves_figure(folds: list[FoldFiles], path: Path) -> None:
    """Training and validation loss (eq. 12) per epoch of every fold."""
    figure, axis = plt.subplots(figsize=(6, 4))
    for fold in folds:
        curves = pd.read_csv(fold.curves)
        line = axis.plot(curves["epoch"], curves["train_loss"], "-", label=f"{fold.name} training")
        axis.plot(
            curves["epoch"],
            curves["val_loss"],
            "--",
            color=line[0].get_color(),
            label=f"{fold.name} validation",
        )
    axis.set_xlabel("epoch")
    axis.set_ylabel("loss (eq. 12)")
    axis.set_yscale("log")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def qualitative_figure(rows: list[QualitativeRow], path: Path) -> None:
    """One row per entry: frame | predicted depth | true depth | registered cloud over CT."""
    figure = plt.figure(figsize=(13, 3.2 * len(rows)))
    for i, row in enumerate(rows):
        valid = row.mask
        top = np.percentile(row.depth[valid], 98)
        if row.true_depth is not None:
            top = max(top, np.percentile(row.true_depth[valid], 98))
        panels = [
            (row.image, "frame", None),
            (np.where(valid, row.depth, np.nan), "predicted depth (mm)", top),
            (
                None if row.true_depth is None else np.where(valid, row.true_depth, np.nan),
                "true depth (mm)",
                top,
            ),
        ]
        for p, (image, title, vmax) in enumerate(panels):
            axis = figure.add_subplot(len(rows), 4, 4 * i + p + 1)
            axis.set_axis_off()
            axis.set_title(f"{row.title}: {title}" if p == 0 else title, fontsize=9)
            if image is None:
                axis.text(0.5, 0.5, "no truth", ha="center", va="center")
            elif vmax is None:
                axis.imshow(image)
            else:
                shown = axis.imshow(image, cmap="turbo", vmin=0, vmax=vmax)
                figure.colorbar(shown, ax=axis, fraction=0.04)
        axis = figure.add_subplot(len(rows), 4, 4 * i + 4, projection="3d")
        axis.set_title("registered cloud (red) on CT (grey)", fontsize=9)
        if row.registered is not None:
            surface, cloud = row.surface, row.registered
            axis.scatter(*surface.T, s=0.2, c="0.6", alpha=0.3)
            axis.scatter(*cloud.T, s=0.5, c="tab:red")
            axis.set_box_aspect(np.ptp(np.vstack([surface, cloud]), axis=0) + 1e-6)
        axis.set_axis_off()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def report_markdown(
    folds: list[FoldFiles],
    calibrations: list[Path],
    sfm_quality: list[Path],
    sparse_stats: list[Path],
    fusions: list[Path],
) -> str:
    """The text of ``results/report/report.md``: evaluation and training-data tables, figures."""
    text = "\n\n".join(
        [
            "# Results",
            "Made by the `report` rule from the files named in each heading.",
            "## Evaluation (results/fold_*/eval.csv)",
            metrics_tables(folds),
            "## Fused models (results/fold_*/fusion.csv, figures in results/fold_*/fusion/)",
            fusion_table(folds, fusions) if fusions else "No fold has a video with CT.",
            "## Training data",
            training_data_tables(calibrations, sfm_quality, sparse_stats),
            "## Figures",
            "![CT residuals](ct_residuals.png)\n\n![qualitative](qualitative.png)\n\n"
            "![training curves](training_curves.png)",
        ]
    )
    return text + "\n"
