# Siamese training of the depth network per fold (paper, "Network Architecture" and
# "Experiment Setup"). The resumable checkpoint results/fold_{patient}/checkpoints/last.pt is
# not declared, so that Snakemake keeps it when a job fails; rerunning resumes from it.


rule train:
    input:
        training=fold_training_sparse,
        validation=fold_validation_sparse,
    output:
        model="results/fold_{patient}/model.pt",
        curves_csv="results/fold_{patient}/training_curves.csv",
        curves_png="results/fold_{patient}/training_curves.png",
    log:
        "logs/train/{patient}.log",
    benchmark:
        "benchmarks/train/{patient}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=8000,
        runtime=60,
        gpu=0 if config["training"].get("device", "auto") == "cpu" else 1,
    params:
        model=config["model"],
        training=config["training"],
    script:
        "../scripts/train.py"
