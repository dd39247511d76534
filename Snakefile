# Self-supervised dense depth estimation for monocular endoscopy (Liu et al., IEEE TMI 2019).
# Main job: snakemake --cores 2 results/fold_patient4/eval.csv
# The paper's studies (every fold, every method): snakemake --cores 2 study

from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/synthesize.smk"
include: "workflow/rules/calibrate.smk"
include: "workflow/rules/undistort.smk"
include: "workflow/rules/sfm.smk"
include: "workflow/rules/filter_points.smk"
include: "workflow/rules/smooth_visibility.smk"
include: "workflow/rules/sparse_data.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/predict.smk"
include: "workflow/rules/inference.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/fusion.smk"
include: "workflow/rules/report.smk"
include: "workflow/rules/study.smk"


rule all:
    default_target: True
    input:
        final_targets(),
