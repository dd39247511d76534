# Conda environment for the workflow's rules (snakemake --use-conda). The same pinned
# packages that `make setup` installs into .venv; torch is the CPU build.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - torch==2.13.0
      - -r requirements.txt
