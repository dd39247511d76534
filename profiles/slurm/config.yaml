# Cluster runs with snakemake-executor-plugin-slurm (installed by `make setup`):
#   snakemake --profile profiles/slurm results/fold_patient4/eval.csv
# Partition and account are the site's and come from the user, on the command line:
#   snakemake TARGETS --profile profiles/slurm --default-resources slurm_partition=P slurm_account=A
# Without them the plugin takes the cluster's default partition (`sinfo`) and guesses the
# account (README, "Cluster"). Every rule declares its own threads, mem_mb and runtime; `train`
# declares `gpu=1` unless training.device is cpu, which the plugin submits as `--gpus=1` (its
# documented resource names: `gpu`, `gpu_model`, or `gres` such as "gpu:a100:1"; add one here
# with set-resources if a site needs a model).
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
set-resources:
  train:
    runtime: 600
    mem_mb: 32000
