# Calibration of each camera of the camera sheet: from its checkerboard recording, or from its
# known intrinsics file (paper, "Data Preprocessing"; docs/training-data.md).


rule calibrate:
    input:
        unpack(camera_calibration_inputs),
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
        board=camera_board,
    script:
        "../scripts/calibrate.py"
