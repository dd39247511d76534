# Depth of every registered frame of a fold's test videos (the paper's application phase).


rule predict:
    input:
        model="results/{study}fold_{patient}{method}/model.pt",
        sparse="results/videos/{video}/sparse",
    output:
        "results/{study}fold_{patient}{method}/predictions/{video}.npz",
    log:
        "logs/predict/{study}{patient}{method}/{video}.log",
    benchmark:
        "benchmarks/predict/{study}{patient}{method}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=20,
    params:
        prediction=config["evaluation"]["prediction"],
        device=config["training"]["device"],
    script:
        "../scripts/predict.py"


rule point_clouds:
    input:
        predictions="results/{study}fold_{patient}{method}/predictions/{video}.npz",
        sparse="results/videos/{video}/sparse",
    output:
        directory("results/{study}fold_{patient}{method}/point_clouds/{video}"),
    log:
        "logs/point_clouds/{study}{patient}{method}/{video}.log",
    benchmark:
        "benchmarks/point_clouds/{study}{patient}{method}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/point_clouds.py"
