"""Self-supervised dense depth estimation for monocular endoscopy (Liu et al., IEEE TMI 2019).

    snakemake --cores 2 results/fold_patient4/eval.csv
"""

from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"


for stage in STAGES:
    if Path(f"workflow/rules/{stage}.smk").exists():

        include: f"workflow/rules/{stage}.smk"


rule all:
    input:
        final_targets(),
    default_target: True
