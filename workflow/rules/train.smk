# Training of the depth network per fold and method (paper, "Network Architecture" and
# "Experiment Setup"). The {method} wildcard is empty for the paper's method (sfl+dcl) and a
# slash and the name for the others of config `methods` (common.smk, method_dir). The resumable checkpoint checkpoints/last.pt beside model.pt is
# not declared, so that Snakemake keeps it when a job fails; rerunning resumes from it.


rule train:
    input:
        training=fold_training_sparse,
        validation=fold_validation_sparse,
    output:
        model="results/fold_{patient}{method}/model.pt",
        curves_csv=report(
            "results/fold_{patient}{method}/training_curves.csv",
            caption="../report/fold_training_curves.rst",
            category="fold_{patient}{method}",
            subcategory="Training",
        ),
        curves_png=report(
            "results/fold_{patient}{method}/training_curves.png",
            caption="../report/fold_training_curves.rst",
            category="fold_{patient}{method}",
            subcategory="Training",
        ),
    log:
        "logs/train/{patient}{method}.log",
    benchmark:
        "benchmarks/train/{patient}{method}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=8000,
        runtime=60,
        gpu=0 if config["training"].get("device", "auto") == "cpu" else 1,
    params:
        model=lambda wildcards: method_section(method_of(wildcards), "model"),
        training=lambda wildcards: method_section(method_of(wildcards), "training"),
    script:
        "../scripts/train.py"
