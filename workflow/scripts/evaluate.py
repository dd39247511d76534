"""A fold's evaluation table (eval.csv) and its per-frame values, from the per-video tables."""

import logging

import pandas as pd

from endodepth.evaluation.fold import summarise
from endodepth.rule_log import log_to

log_to(snakemake.log[0], f"evaluation of fold {snakemake.wildcards.patient}")
per_frame = pd.concat([pd.read_parquet(path) for path in snakemake.input], ignore_index=True)
per_frame.insert(0, "fold", f"fold_{snakemake.wildcards.patient}")
per_frame.to_parquet(snakemake.output.per_frame, index=False)
summary = summarise(per_frame, f"fold_{snakemake.wildcards.patient}", snakemake.params.method)
summary.to_csv(snakemake.output.summary, index=False)
logging.info("wrote %d summary rows from %d per-frame values", len(summary), len(per_frame))
