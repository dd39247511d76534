# The study across folds and methods (paper, Table I, Fig. 3, Fig. 4; rule `study`): the
# configured test patients (study.folds) and methods (study.methods, the paper's first). The
# config's study section is optional, so it is read only when the rule runs.


rule study:
    input:
        unpack(study_inputs),
    output:
        markdown=report(
            "results/study/study.md",
            caption="../report/study.rst",
            category="Study",
        ),
        table_1=report(
            "results/study/table_1.csv",
            caption="../report/study_table_1.rst",
            category="Study",
        ),
        cross_patient=report(
            "results/study/cross_patient.csv",
            caption="../report/study_cross_patient.rst",
            category="Study",
        ),
        methods_per_fold=report(
            "results/study/methods_per_fold.csv",
            caption="../report/study_methods_per_fold.rst",
            category="Study",
        ),
        fig_methods_per_fold=report(
            "results/study/fig_methods_per_fold.png",
            caption="../report/study_fig_methods_per_fold.rst",
            category="Study",
        ),
        wilcoxon=report(
            "results/study/wilcoxon.csv",
            caption="../report/study_wilcoxon.rst",
            category="Study",
        ),
        fig_4a=report(
            "results/study/fig_4a_ct_per_patient.png",
            caption="../report/study_fig_4a.rst",
            category="Study",
        ),
        fig_4b=report(
            "results/study/fig_4b_ct_per_method.png",
            caption="../report/study_fig_4b.rst",
            category="Study",
        ),
        fusion=report(
            "results/study/fusion.csv",
            caption="../report/study_fusion.rst",
            category="Study",
        ),
        fig_3=report(
            "results/study/fig_3_qualitative.png",
            caption="../report/study_fig_3.rst",
            category="Study",
        ),
    log:
        "logs/study/study.log",
    benchmark:
        "benchmarks/study/study.tsv"
    conda:
        "../../envs/endodepth.yaml"
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    params:
        folds=study_param("folds"),
        methods=study_param("methods"),
        figure_fold=study_param("figure_fold"),
        scaling=study_param("scaling"),
        reference_folds=sfm_reference_folds,
        fused_method=study_fused_method,
    script:
        "../scripts/study.py"
