"""Rule study: Table I, the cross-patient table, the Wilcoxon tests and Fig. 3, 4a, 4b across
the configured folds and methods, under results/study/."""

import logging
from pathlib import Path

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.evaluation.report import FoldFiles, QualitativeFiles, ct_residual_boxplot
from endodepth.evaluation.study import (
    SFM_REFERENCE,
    cross_patient_table,
    ct_per_method_boxplot,
    fused_models_table,
    methods_per_fold_figure,
    methods_per_fold_table,
    qualitative_rows,
    qualitative_study_figure,
    read_per_frame,
    study_markdown,
    table_1,
    wilcoxon_tables,
)
from endodepth.rule_log import log_to

log_to(snakemake.log[0], "study")
inputs, params, output = snakemake.input, snakemake.params, snakemake.output
methods, paper = list(params.methods), params.methods[0]
per_frame_paths = {
    (p, m): Path(path)
    for (p, m), path in zip(
        [(p, m) for p in params.folds for m in methods], inputs.per_frame, strict=True
    )
}
per_frame = pd.concat(
    [read_per_frame(path, f"fold_{p}", m) for (p, m), path in per_frame_paths.items()],
    ignore_index=True,
)
figure_fold = f"fold_{params.figure_fold}"
references = [
    read_per_frame(path, f"fold_{p}", SFM_REFERENCE)
    for p, path in zip(params.reference_folds, inputs.sfm_reference, strict=True)
]

tables = {
    "table_1": table_1(pd.concat([per_frame, *references], ignore_index=True), params.scaling),
    "cross_patient": cross_patient_table(per_frame, paper, params.scaling),
    "methods_per_fold": methods_per_fold_table(per_frame, paper, params.scaling),
    "wilcoxon": wilcoxon_tables(
        per_frame, [f"fold_{p}" for p in params.folds], methods, params.scaling
    ),
    "fusion": fused_models_table([Path(path) for path in inputs.fusions]),
}
for name, table in tables.items():
    with atomic_path(output[name]) as path:
        table.to_csv(path, index=False)

folds = [
    FoldFiles(f"fold_{p}", Path(summary), per_frame_paths[p, paper], Path(curves))
    for p, summary, curves in zip(params.folds, inputs.summaries, inputs.curves, strict=True)
]
with atomic_path(output.fig_methods_per_fold) as path:
    methods_per_fold_figure(tables["methods_per_fold"], path)
with atomic_path(output.fig_4a) as path:
    ct_residual_boxplot(folds, path)
with atomic_path(output.fig_4b) as path:
    ct_per_method_boxplot(per_frame, figure_fold, methods, tables["wilcoxon"], path, paper)

with_ct = "ct_clouds" in inputs.keys()
qualitative = {
    m: QualitativeFiles(
        Path(predictions),
        Path(inputs.sparse),
        per_frame_paths[params.figure_fold, m],
        ct_clouds=Path(inputs.ct_clouds[i]) if with_ct else None,
        ct_surface=Path(inputs.ct_surface) if with_ct else None,
    )
    for i, (m, predictions) in enumerate(zip(methods, inputs.predictions, strict=True))
}
rows = qualitative_rows(Path(inputs.sparse).parent.name, qualitative)
with atomic_path(output.fig_3) as path:
    qualitative_study_figure(rows, path)

figures = {
    "Fig. 4a: CT residual per test patient": Path(output.fig_4a).name,
    "Fig. 4b: CT residual per method": Path(output.fig_4b).name,
    "Fig. 3: qualitative comparison": Path(output.fig_3).name,
    "Every method on every fold": Path(output.fig_methods_per_fold).name,
}
markdown = study_markdown(
    tables["table_1"],
    tables["cross_patient"],
    tables["wilcoxon"],
    tables["methods_per_fold"],
    figures,
    paper,
    params.scaling,
    fused=tables["fusion"] if params.fused_method else None,
    fused_method=params.fused_method,
)
with atomic_path(output.markdown) as path:
    path.write_text(markdown)
logging.info("study of methods %s on folds %s written", ", ".join(methods), ", ".join(params.folds))
