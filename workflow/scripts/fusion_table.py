"""Rule fusion: the fusion metrics of a fold's test videos in one table."""

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.rule_log import log_to

log_to(snakemake.log[0], f"fusion table of fold {snakemake.wildcards.patient}")
tables = [pd.read_csv(path) for path in snakemake.input]
table = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()
table.insert(0, "fold", f"fold_{snakemake.wildcards.patient}")
with atomic_path(snakemake.output[0]) as path:
    table.to_csv(path, index=False)
