"""Result report across folds: the paper's tables for our data and the figures beside them.

Tables (Markdown): Table I (SfM-based evaluation), the dense-truth and CT evaluations, and the
training-data statistics (calibration, SfM quality, sparse data). Figures (PNG): box plots of
the CT residual errors per fold (as the paper's Fig. 4), a qualitative figure (frame | predicted
depth | true depth | registered cloud over the CT surface), and the training curves.
Every number comes from a file of the pipeline, named in the report's captions.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = [
    "FoldFiles",
    "ct_residual_boxplot",
    "metrics_tables",
    "qualitative_figure",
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


def training_data_tables(
    calibrations: list[Path], sfm_quality: list[Path], sparse_stats: list[Path]
) -> str:
    """Markdown tables of the calibration, SfM quality (chosen attempt) and sparse data."""
    calibration_rows = []
    for path in calibrations:
        data = json.loads(path.read_text())
        calibration_rows.append(
            {"camera": path.parent.name}
            | {k: data[k] for k in ("rms_px", "views_used", "boards_found") if k in data}
        )
    quality = []
    for path in sfm_quality:
        table = pd.read_csv(path, sep="\t")
        chosen = table[table["chosen"].astype(bool)] if "chosen" in table else table.tail(1)
        quality.append(
            chosen.assign(video=path.parent.name).drop(columns="problems", errors="ignore")
        )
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
    figure, axis = plt.subplots(figsize=(1.5 + 1.2 * max(len(values), 1), 4))
    if values:
        axis.boxplot(values, tick_labels=labels)
    axis.set_xlabel("test patient")
    axis.set_ylabel("residual error (mm)")
    axis.set_title("CT-based evaluation")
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


def qualitative_figure(
    rows: list[dict],
    path: Path,
) -> None:
    """One row per entry: frame | predicted depth | true depth | registered cloud over CT.

    Each entry holds ``title``, ``image (H, W, 3)``, ``depth (H, W)`` (scaled prediction),
    ``true_depth (H, W)`` or None, ``mask (H, W)``, ``registered (P, 3)`` or None and
    ``surface (V, 3)`` CT vertices near the registered cloud.
    """
    figure = plt.figure(figsize=(13, 3.2 * len(rows)))
    for i, row in enumerate(rows):
        valid = row["mask"]
        top = np.percentile(row["depth"][valid], 98)
        if row["true_depth"] is not None:
            top = max(top, np.percentile(row["true_depth"][valid], 98))
        panels = [
            (row["image"], "frame", None),
            (np.where(valid, row["depth"], np.nan), "predicted depth (mm)", top),
            (
                None if row["true_depth"] is None else np.where(valid, row["true_depth"], np.nan),
                "true depth (mm)",
                top,
            ),
        ]
        for p, (image, title, vmax) in enumerate(panels):
            axis = figure.add_subplot(len(rows), 4, 4 * i + p + 1)
            axis.set_axis_off()
            axis.set_title(f"{row['title']}: {title}" if p == 0 else title, fontsize=9)
            if image is None:
                axis.text(0.5, 0.5, "no truth", ha="center", va="center")
            elif vmax is None:
                axis.imshow(image)
            else:
                shown = axis.imshow(image, cmap="turbo", vmin=0, vmax=vmax)
                figure.colorbar(shown, ax=axis, fraction=0.04)
        axis = figure.add_subplot(len(rows), 4, 4 * i + 4, projection="3d")
        axis.set_title("registered cloud (red) on CT (grey)", fontsize=9)
        if row["registered"] is not None:
            surface, cloud = row["surface"], row["registered"]
            axis.scatter(*surface.T, s=0.2, c="0.6", alpha=0.3)
            axis.scatter(*cloud.T, s=0.5, c="tab:red")
            axis.set_box_aspect(np.ptp(np.vstack([surface, cloud]), axis=0) + 1e-6)
        axis.set_axis_off()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
