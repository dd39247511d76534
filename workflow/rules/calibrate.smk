# Checkerboard calibration of each camera from its calibration video (paper, "Data Preprocessing").


rule calibrate:
    input:
        video=camera_calibration_video,
    output:
        "results/cameras/{camera}/calibration.json",
    log:
        "logs/calibrate/{camera}.log",
    benchmark:
        "benchmarks/calibrate/{camera}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    params:
        calibration=config["calibration"],
    script:
        "../scripts/calibrate.py"
