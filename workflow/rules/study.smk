# The study across folds, methods and seeds (paper, Table I, Fig. 3, Fig. 4; rule `study`): the
# configured test patients (study.folds), methods (study.methods, the paper's first) and seeds
# (study.seeds), trained as the study's own runs under results/<study.name>/ on
# study.train_threads threads each. The config's study section is optional, so it is read only
# when the rule runs.


rule study:
    input:
        unpack(study_inputs),
    output:
        markdown=report(
            f"results/{STUDY_NAME}/study.md",
            caption="../report/study.rst",
            category="Study",
        ),
        table_1=report(
            f"results/{STUDY_NAME}/table_1.csv",
            caption="../report/study_table_1.rst",
            category="Study",
        ),
        cross_patient=report(
            f"results/{STUDY_NAME}/cross_patient.csv",
            caption="../report/study_cross_patient.rst",
            category="Study",
        ),
        methods_per_fold=report(
            f"results/{STUDY_NAME}/methods_per_fold.csv",
            caption="../report/study_methods_per_fold.rst",
            category="Study",
        ),
        fig_methods_per_fold=report(
            f"results/{STUDY_NAME}/fig_methods_per_fold.png",
            caption="../report/study_fig_methods_per_fold.rst",
            category="Study",
        ),
        comparisons=report(
            f"results/{STUDY_NAME}/comparisons.csv",
            caption="../report/study_comparisons.rst",
            category="Study",
        ),
        runs=report(
            f"results/{STUDY_NAME}/runs.csv",
            caption="../report/study_runs.rst",
            category="Study",
        ),
        fig_runs=report(
            f"results/{STUDY_NAME}/fig_runs.png",
            caption="../report/study_fig_runs.rst",
            category="Study",
        ),
        fig_4a=report(
            f"results/{STUDY_NAME}/fig_4a_ct_per_patient.png",
            caption="../report/study_fig_4a.rst",
            category="Study",
        ),
        fig_4b=report(
            f"results/{STUDY_NAME}/fig_4b_ct_per_method.png",
            caption="../report/study_fig_4b.rst",
            category="Study",
        ),
        fusion=report(
            f"results/{STUDY_NAME}/fusion.csv",
            caption="../report/study_fusion.rst",
            category="Study",
        ),
        fig_3=report(
            f"results/{STUDY_NAME}/fig_3_qualitative.png",
            caption="../report/study_fig_3.rst",
            category="Study",
        ),
    log:
        f"logs/study/{STUDY_NAME}.log",
    benchmark:
        f"benchmarks/study/{STUDY_NAME}.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        folds=study_param("folds"),
        methods=study_param("methods"),
        runs=study_run_param,
        comparisons=study_param("comparisons"),
        figure_fold=study_param("figure_fold"),
        scaling=study_param("scaling"),
        reference_folds=sfm_reference_folds,
        fused_method=study_fused_method,
    script:
        "../scripts/study.py"
