# Sparse-form training data of each video at training resolution (paper, "Training Data").


rule sparse_data:
    input:
        undistorted="results/videos/{video}/undistorted",
        model="results/videos/{video}/sfm",
        points="results/videos/{video}/points.parquet",
        visibility="results/videos/{video}/visibility.parquet",
        calibration=video_calibration,
    output:
        sparse=directory("results/videos/{video}/sparse"),
        stats="results/videos/{video}/sparse_stats.tsv",
    log:
        "logs/sparse_data/{video}.log",
    benchmark:
        "benchmarks/sparse_data/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        sparse_data=config["sparse_data"],
        down_blocks=len(config["model"]["down_layers"]),
    script:
        "../scripts/sparse_data.py"
