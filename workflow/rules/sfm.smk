# COLMAP structure from motion of each undistorted video, through pycolmap, in three jobs:
# features (SIFT) and matches, each on every thread (the same features and matches on any
# number), then mapping and the frame checks (one thread in the deterministic mode,
# sfm.deterministic, the default: COLMAP's mapping varies from run to run on more). The
# features and matches databases are temporary files.


rule sfm_features:
    input:
        "results/videos/{video}/undistorted",
    output:
        temp("results/videos/{video}/sfm_features.db"),
    log:
        "logs/sfm_features/{video}.log",
    benchmark:
        "benchmarks/sfm_features/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        sfm=sfm_section,
    script:
        "../scripts/sfm_features.py"


rule sfm_matches:
    input:
        "results/videos/{video}/sfm_features.db",
    output:
        temp("results/videos/{video}/sfm_matches.db"),
    log:
        "logs/sfm_matches/{video}.log",
    benchmark:
        "benchmarks/sfm_matches/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=60,
    params:
        sfm=sfm_section,
    script:
        "../scripts/sfm_matches.py"


rule sfm:
    input:
        undistorted="results/videos/{video}/undistorted",
        matches="results/videos/{video}/sfm_matches.db",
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
        sfm=sfm_section,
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
