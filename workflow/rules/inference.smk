# Depth for any video with a trained model, no SfM needed (the paper's application phase).
# {model} is a folder results/{model}/ holding model.pt: a fold (fold_patient4, trained on
# demand) or a model copied there.


rule infer:
    input:
        model="results/{model}/model.pt",
        undistorted="results/videos/{video}/undistorted",
    output:
        directory("results/inference/{model}/{video}"),
    log:
        "logs/infer/{model}/{video}.log",
    benchmark:
        "benchmarks/infer/{model}/{video}.tsv"
    wildcard_constraints:
        model="[A-Za-z0-9_-]+",
    conda:
        "../../envs/endodepth.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=30,
    params:
        inference=config["inference"],
        training_grid={key: config["sparse_data"][key] for key in ["height", "width"]},
        device=config["training"]["device"],
    script:
        "../scripts/infer.py"
