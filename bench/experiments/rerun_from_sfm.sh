#!/usr/bin/env bash
# Rerun the chain after SfM on another run's SfM outputs and compare eval.csv with that run's:
# the check that a change alters nothing downstream of SfM (SfM itself is the slow part).
#
#   bash bench/experiments/rerun_from_sfm.sh OTHER_RUN_DIR [TARGET]
#
# OTHER_RUN_DIR is a finished run's working directory (with results/). This checkout gets a copy
# of its synthetic data and SfM models; calibrate and undistort run again (SfM is not), then the
# rest of the chain with --rerun-triggers mtime. Prints whether eval.csv and model.pt equal it.
# It writes into the results/ of the checkout it is in: run it in a checkout of its own.
set -euo pipefail
other=$(realpath "$1")
target=${2:-results/fold_patient4/eval.csv}
cd "$(dirname "$0")/../.."
mkdir -p results/videos
cp -a "$other/results/synthetic" results/
for video in "$other"/results/videos/*; do
    name=$(basename "$video")
    mkdir -p "results/videos/$name"
    cp -a "$video/sfm" "$video/sfm_quality.tsv" "results/videos/$name/"
done
SM=".venv/bin/snakemake --cores 2 --rerun-triggers mtime"
$SM --until undistort -- "$target"
find results/videos -path '*sfm*' -exec touch {} +
$SM -- "$target"
fold=$(dirname "$target")
cmp "$other/$target" "$target" && echo "eval.csv identical"
cmp "$other/$fold/model.pt" "$fold/model.pt" && echo "model.pt identical"
