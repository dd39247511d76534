# The embedded synthetic dataset: one job per subject (docs/synthetic.md).


rule synthesize:
    output:
        video="results/synthetic/{subject}/video.mp4",
        calibration_video="results/synthetic/{subject}/calibration.mp4",
        ct_surface="results/synthetic/{subject}/ct_surface.ply",
        landmarks="results/synthetic/{subject}/landmarks.csv",
        contact_sheet="results/synthetic/{subject}/contact_sheet.png",
        truth=directory("results/synthetic/{subject}/truth"),
    log:
        "logs/synthesize/{subject}.log",
    benchmark:
        "benchmarks/synthesize/{subject}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2500,
        runtime=10,
    params:
        synthetic=synthetic_section,
    script:
        "../scripts/synthesize.py"
