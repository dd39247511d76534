"""Rule study: Table I, the comparisons, the cross-patient table and Fig. 3, 4a, 4b across the
study's runs (folds, methods, seeds), under results/<study.name>/."""

import logging
from pathlib import Path

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.evaluation.report import FoldFiles, QualitativeFiles, ct_residual_boxplot
from endodepth.evaluation.study import (
    SFM_REFERENCE,
    comparisons_table,
    cross_patient_table,
    ct_per_method_boxplot,
    fused_models_table,
    methods_per_fold_figure,
    methods_per_fold_table,
    qualitative_rows,
    qualitative_study_figure,
    read_per_frame,
    run_table,
    runs_figure,
    study_markdown,
    table_1,
    write_table,
)
from endodepth.rule_log import log_to

log_to(snakemake.log[0], "study")
inputs, params, output = snakemake.input, snakemake.params, snakemake.output
methods, paper = list(params.methods), params.methods[0]
per_frame = pd.concat(
    [
        read_per_frame(path, f"fold_{p}", m, k)
        for (p, m, k), path in zip(params.runs, inputs.per_frame, strict=True)
    ],
    ignore_index=True,
)
runs_and_paths = list(zip(params.runs, inputs.per_frame, strict=True))
seed_0 = {(p, m): Path(path) for (p, m, k), path in runs_and_paths if k == 0}
figure_fold = f"fold_{params.figure_fold}"
references = [
    read_per_frame(path, f"fold_{p}", SFM_REFERENCE)
    for p, path in zip(params.reference_folds, inputs.sfm_reference, strict=True)
]
runs = run_table(pd.concat([per_frame, *references], ignore_index=True), params.scaling)
method_runs = runs[runs["method"] != SFM_REFERENCE]

tables = {
    "runs": runs,
    "table_1": table_1(runs),
    "comparisons": comparisons_table(method_runs, [tuple(pair) for pair in params.comparisons]),
    "cross_patient": cross_patient_table(method_runs, paper),
    "methods_per_fold": methods_per_fold_table(method_runs, paper),
    "fusion": fused_models_table([Path(path) for path in inputs.fusions]),
}
for name, table in tables.items():
    with atomic_path(output[name]) as path:
        write_table(table, path)

folds = [
    FoldFiles(f"fold_{p}", Path(summary), seed_0[p, paper], Path(curves))
    for p, summary, curves in zip(params.folds, inputs.summaries, inputs.curves, strict=True)
]
with atomic_path(output.fig_methods_per_fold) as path:
    methods_per_fold_figure(tables["methods_per_fold"], path)
with atomic_path(output.fig_runs) as path:
    runs_figure(method_runs, tables["table_1"], path)
with atomic_path(output.fig_4a) as path:
    ct_residual_boxplot(folds, path)
with atomic_path(output.fig_4b) as path:
    ct_per_method_boxplot(per_frame, figure_fold, methods, path)

with_ct = "ct_clouds" in inputs.keys()
qualitative = {
    m: QualitativeFiles(
        Path(predictions),
        Path(inputs.sparse),
        seed_0[params.figure_fold, m],
        ct_clouds=Path(inputs.ct_clouds[i]) if with_ct else None,
        ct_surface=Path(inputs.ct_surface) if with_ct else None,
    )
    for i, (m, predictions) in enumerate(zip(methods, inputs.predictions, strict=True))
}
rows = qualitative_rows(Path(inputs.sparse).parent.name, qualitative)
with atomic_path(output.fig_3) as path:
    qualitative_study_figure(rows, path)

figures = {
    "Every run": Path(output.fig_runs).name,
    "Fig. 4a: CT residual per test patient": Path(output.fig_4a).name,
    "Fig. 4b: CT residual per method": Path(output.fig_4b).name,
    "Fig. 3: qualitative comparison": Path(output.fig_3).name,
    "Every method on every fold": Path(output.fig_methods_per_fold).name,
}
markdown = study_markdown(
    tables["table_1"],
    tables["comparisons"],
    tables["cross_patient"],
    tables["methods_per_fold"],
    figures,
    paper,
    params.scaling,
    fused=tables["fusion"] if params.fused_method else None,
    fused_method=params.fused_method,
)
with atomic_path(output.markdown) as path:
    path.write_text(markdown)
logging.info(
    "study of %d runs (methods %s on folds %s) written",
    len(method_runs),
    ", ".join(methods),
    ", ".join(params.folds),
)
