"""Report across folds: Markdown tables and PNG figures under results/report/."""

import logging
from pathlib import Path

from endodepth.evaluation.report import (
    FoldFiles,
    QualitativeFiles,
    ct_residual_boxplot,
    qualitative_figure,
    qualitative_row,
    report_markdown,
    training_curves_figure,
)
from endodepth.rule_log import log_to

log_to(snakemake.log[0], "report")
inputs, params = snakemake.input, snakemake.params
folds = [
    FoldFiles(f"fold_{p}", Path(s), Path(f), Path(c))
    for p, s, f, c in zip(
        params.folds, inputs.summaries, inputs.per_frame, inputs.curves, strict=True
    )
]


def optional_input(name):
    return Path(inputs[name]) if name in inputs.keys() else None


def qualitative_files(patient, predictions, sparse, fold):
    return QualitativeFiles(
        Path(predictions),
        Path(sparse),
        fold.per_frame,
        ct_clouds=optional_input(f"ct_clouds_{patient}"),
        ct_surface=optional_input(f"ct_surface_{patient}"),
        truth=optional_input(f"truth_{patient}"),
    )


rows = [
    qualitative_row(video, qualitative_files(p, predictions, sparse, fold))
    for p, video, predictions, sparse, fold in zip(
        params.folds, params.videos, inputs.predictions, inputs.sparse, folds, strict=True
    )
]
qualitative_figure(rows, Path(snakemake.output.qualitative))
ct_residual_boxplot(folds, Path(snakemake.output.residuals))
training_curves_figure(folds, Path(snakemake.output.curves))
markdown = report_markdown(
    folds,
    [Path(p) for p in inputs.calibrations],
    [Path(p) for p in inputs.sfm_quality],
    [Path(p) for p in inputs.sparse_stats],
    [Path(p) for p in inputs.fusions],
)
Path(snakemake.output.markdown).write_text(markdown)
logging.info("report written for folds %s", ", ".join(params.folds))
