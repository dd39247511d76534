# Tables and figures across the folds that exist in the config (rule `report`).


rule report:
    input:
        unpack(report_inputs),
    output:
        markdown=report(
            "results/report/report.md",
            caption="../report/tables.rst",
            category="Tables",
        ),
        residuals=report(
            "results/report/ct_residuals.png",
            caption="../report/ct_residuals.rst",
            category="Figures",
        ),
        qualitative=report(
            "results/report/qualitative.png",
            caption="../report/qualitative.rst",
            category="Figures",
        ),
        curves=report(
            "results/report/training_curves.png",
            caption="../report/training_curves.rst",
            category="Figures",
        ),
    log:
        "logs/report/report.log",
    benchmark:
        "benchmarks/report/report.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        folds=config["folds"]["test"],
        videos=[qualitative_video(p) for p in config["folds"]["test"]],
    script:
        "../scripts/report.py"
