# COLMAP structure from motion of each undistorted video, through pycolmap. One thread in the
# deterministic mode (sfm.deterministic, the default): COLMAP varies from run to run on more.


rule sfm:
    input:
        "results/videos/{video}/undistorted",
    output:
        model=directory("results/videos/{video}/sfm"),
        quality="results/videos/{video}/sfm_quality.tsv",
    log:
        "logs/sfm/{video}.log",
    benchmark:
        "benchmarks/sfm/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1 if config["sfm"]["deterministic"] else 2
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        sfm=config["sfm"],
    script:
        "../scripts/sfm.py"


rule sfm_figure:
    input:
        model="results/videos/{video}/sfm",
        quality="results/videos/{video}/sfm_quality.tsv",
        undistorted="results/videos/{video}/undistorted",
    output:
        "results/videos/{video}/sfm_figure.png",
    log:
        "logs/sfm_figure/{video}.log",
    benchmark:
        "benchmarks/sfm_figure/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/sfm_figure.py"
