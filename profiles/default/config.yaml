# Local runs: `snakemake` run from the repository root picks this profile up by itself (profiles/default).
cores: 2
printshellcmds: true
rerun-incomplete: true
keep-going: false
show-failed-logs: true
resources:
  gpu: 1
