# Undistorted frames and field-of-view mask of each video (paper, "Data Preprocessing").


rule undistort:
    input:
        unpack(undistort_inputs),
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
        undistort=undistort_section,
        segment=video_segment,
    script:
        "../scripts/undistort.py"
