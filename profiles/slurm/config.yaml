# Cluster runs: snakemake --profile profiles/slurm results/fold_patient4/eval.csv
# Needs snakemake-executor-plugin-slurm (installed by `make setup`).
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
default-resources:
  slurm_partition: "main"
  runtime: 60
  mem_mb: 8000
set-resources:
  train:
    slurm_extra: "'--gres=gpu:1'"
    runtime: 600
    mem_mb: 32000
