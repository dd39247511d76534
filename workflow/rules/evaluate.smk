# Evaluation of a fold (paper, "Experiment Setup"): against SfM, dense truth and CT.


rule evaluate_sfm:
    input:
        predictions="results/{study}fold_{patient}{method}/predictions/{video}.npz",
        sparse="results/videos/{video}/sparse",
    output:
        "results/{study}fold_{patient}{method}/eval/{video}.sfm.parquet",
    log:
        "logs/evaluate_sfm/{study}{patient}{method}/{video}.log",
    benchmark:
        "benchmarks/evaluate_sfm/{study}{patient}{method}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        prediction=config["evaluation"]["prediction"],
    script:
        "../scripts/evaluate_sfm.py"


rule evaluate_dense_truth:
    input:
        predictions="results/{study}fold_{patient}{method}/predictions/{video}.npz",
        sparse="results/videos/{video}/sparse",
        truth=sheet_file("truth"),
    output:
        "results/{study}fold_{patient}{method}/eval/{video}.dense_truth.parquet",
    log:
        "logs/evaluate_dense_truth/{study}{patient}{method}/{video}.log",
    benchmark:
        "benchmarks/evaluate_dense_truth/{study}{patient}{method}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        dense_truth=config["evaluation"]["dense_truth"],
        prediction=config["evaluation"]["prediction"],
    script:
        "../scripts/evaluate_dense_truth.py"


rule evaluate_sfm_reference:
    input:
        sparse="results/videos/{video}/sparse",
        truth=sheet_file("truth"),
    output:
        "results/sfm_reference/{video}.parquet",
    log:
        "logs/evaluate_sfm_reference/{video}.log",
    benchmark:
        "benchmarks/evaluate_sfm_reference/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        prediction=config["evaluation"]["prediction"],
    script:
        "../scripts/evaluate_sfm_reference.py"


rule evaluate_ct:
    input:
        predictions="results/{study}fold_{patient}{method}/predictions/{video}.npz",
        sparse="results/videos/{video}/sparse",
        ct_surface=sheet_file("ct_surface"),
        landmarks=sheet_file("landmarks"),
        truth=optional_truth,
    output:
        table="results/{study}fold_{patient}{method}/eval/{video}.ct.parquet",
        clouds="results/{study}fold_{patient}{method}/eval/{video}.ct_clouds.npz",
    log:
        "logs/evaluate_ct/{study}{patient}{method}/{video}.log",
    benchmark:
        "benchmarks/evaluate_ct/{study}{patient}{method}/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    params:
        ct=config["evaluation"]["ct"],
        imlop=config["imlop"],
    script:
        "../scripts/evaluate_ct.py"


rule evaluate:
    input:
        fold_evaluations,
    output:
        summary=report(
            "results/{study}fold_{patient}{method}/eval.csv",
            caption="../report/fold_eval.rst",
            category="{study}fold_{patient}{method}",
            subcategory="Evaluation",
        ),
        table=report(
            "results/{study}fold_{patient}{method}/eval.html",
            caption="../report/fold_eval.rst",
            category="{study}fold_{patient}{method}",
            subcategory="Evaluation",
        ),
        per_frame="results/{study}fold_{patient}{method}/eval_per_frame.parquet",
    log:
        "logs/evaluate/{study}{patient}{method}.log",
    benchmark:
        "benchmarks/evaluate/{study}{patient}{method}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        method=method_of,
        seed=seed_of,
    script:
        "../scripts/evaluate.py"
