# Visibility of each video's filtered points, smoothed over registered frames (paper, range 30).


rule smooth_visibility:
    input:
        model="results/videos/{video}/sfm",
        points="results/videos/{video}/points.parquet",
    output:
        "results/videos/{video}/visibility.parquet",
    log:
        "logs/smooth_visibility/{video}.log",
    benchmark:
        "benchmarks/smooth_visibility/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        visibility=config["visibility"],
    script:
        "../scripts/smooth_visibility.py"
