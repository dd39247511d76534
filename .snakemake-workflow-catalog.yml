# How the Snakemake workflow catalog shows this workflow (its usage and deployment).
usage:
  mandatory-flags:
    desc: >-
      Give the number of cores (the default profile profiles/default sets 2) and a target: the
      main job is results/fold_patient4/eval.csv (one fold trained and evaluated on the
      embedded synthetic dataset), `study` runs the paper's studies. Edit config/config.yaml
      and the sheets config/videos.tsv and config/cameras.tsv for your own videos
      (config/README.md).
    flags: --cores 2
  software-stack-deployment:
    conda: true
    singularity: false
    singularity+conda: false
  report: true
