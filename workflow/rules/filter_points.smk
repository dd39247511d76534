# Outlier flags of each video's sparse SfM cloud (paper, "Data Preprocessing").


rule filter_points:
    input:
        model="results/videos/{video}/sfm",
        undistorted="results/videos/{video}/undistorted",
    output:
        "results/videos/{video}/points.parquet",
    log:
        "logs/filter_points/{video}.log",
    benchmark:
        "benchmarks/filter_points/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        filter_points=config["filter_points"],
    script:
        "../scripts/filter_points.py"
