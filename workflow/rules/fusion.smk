# Fusion of a test video's depths into one 3D model, scored against CT (docs/evaluation.md, 7).


rule fuse:
    input:
        predictions="results/{study}fold_{patient}/predictions/{video}.npz",
        sparse="results/videos/{video}/sparse",
        ct_surface=sheet_file("ct_surface"),
        landmarks=sheet_file("landmarks"),
        truth=optional_truth,
    output:
        fused="results/{study}fold_{patient}/fusion/{video}/fused.ply",
        reference="results/{study}fold_{patient}/fusion/{video}/sfm_reference.ply",
        metrics="results/{study}fold_{patient}/fusion/{video}/metrics.csv",
        figure="results/{study}fold_{patient}/fusion/{video}/figure.png",
    log:
        "logs/fuse/{study}{patient}/{video}.log",
    benchmark:
        "benchmarks/fuse/{study}{patient}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    params:
        fusion=config["evaluation"]["fusion"],
        imlop=config["imlop"],
    script:
        "../scripts/fuse.py"


rule fusion:
    input:
        fold_fusions,
    output:
        "results/{study}fold_{patient}/fusion.csv",
    log:
        "logs/fusion/{study}{patient}.log",
    benchmark:
        "benchmarks/fusion/{study}{patient}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/fusion_table.py"
