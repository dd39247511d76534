# Undistorted frames and field-of-view mask of each video (paper, "Data Preprocessing").


rule undistort:
    input:
        video=sheet_file("video_file"),
        calibration=video_calibration,
    output:
        directory("results/videos/{video}/undistorted"),
    log:
        "logs/undistort/{video}.log",
    benchmark:
        "benchmarks/undistort/{video}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    params:
        undistort=config["undistort"],
    script:
        "../scripts/undistort.py"
