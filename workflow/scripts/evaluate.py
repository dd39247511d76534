"""A fold's evaluation table (eval.csv, and as an HTML page for the report) and its per-frame
values, from the per-video tables."""

import logging

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.evaluation.fold import summarise
from endodepth.evaluation.report import summary_html
from endodepth.rule_log import log_to

log_to(snakemake.log[0], f"evaluation of fold {snakemake.wildcards.patient}")
per_frame = pd.concat([pd.read_parquet(path) for path in snakemake.input], ignore_index=True)
per_frame.insert(0, "seed", snakemake.params.seed)
per_frame.insert(0, "method", snakemake.params.method)
per_frame.insert(0, "fold", f"fold_{snakemake.wildcards.patient}")
with atomic_path(snakemake.output.per_frame) as path:
    per_frame.to_parquet(path, index=False)
summary = summarise(per_frame, f"fold_{snakemake.wildcards.patient}", snakemake.params.method)
with atomic_path(snakemake.output.summary) as path:
    summary.to_csv(path, index=False)
with atomic_path(snakemake.output.table) as path:
    path.write_text(summary_html(summary))
logging.info("wrote %d summary rows from %d per-frame values", len(summary), len(per_frame))
