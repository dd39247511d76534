# Training of the depth network per fold, method and seed (paper, "Network Architecture" and
# "Experiment Setup"). The {method} wildcard is empty for the paper's method (sfl+dcl) and a
# slash and the name for the others of config `methods`, then /seed<k> for seed k > 0
# (common.smk, method_dir); {study} is empty for the folds of config `folds` and a study's
# name and a slash for the runs of that study (results/study/fold_patient1/sfl/seed2/). The
# resumable checkpoint checkpoints/last.pt beside model.pt is not declared, so that Snakemake
# keeps it when a job fails; rerunning resumes from it.


rule train:
    input:
        training=fold_training_sparse,
        validation=fold_validation_sparse,
    output:
        model="results/{study}fold_{patient}{method}/model.pt",
        curves_csv=report(
            "results/{study}fold_{patient}{method}/training_curves.csv",
            caption="../report/fold_training_curves.rst",
            category="{study}fold_{patient}{method}",
            subcategory="Training",
        ),
        curves_png=report(
            "results/{study}fold_{patient}{method}/training_curves.png",
            caption="../report/fold_training_curves.rst",
            category="{study}fold_{patient}{method}",
            subcategory="Training",
        ),
    log:
        "logs/train/{study}{patient}{method}.log",
    benchmark:
        "benchmarks/train/{study}{patient}{method}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: train_threads
    resources:
        mem_mb=8000,
        runtime=60,
        gpu=0 if config["training"].get("device", "auto") == "cpu" else 1,
    params:
        model=lambda wildcards: method_section(method_of(wildcards), "model"),
        training=training_section,
    script:
        "../scripts/train.py"
