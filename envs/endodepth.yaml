# Conda environment for the workflow's rules (snakemake --sdm conda). Self-contained, since
# Snakemake builds it from a copy: the same pins as envs/requirements.txt (the runtime ones;
# the development tools pytest, ruff and snakefmt are left out) and the same torch as
# envs/setup.sh, the CPU build from PyTorch's CPU index (on Linux pip prefers its 2.13.0+cpu
# to PyPI's CUDA build of 2.13.0). libusb: the system library Open3D loads. The endodepth
# library itself comes from the repository's src/, which the Snakefile puts on the scripts'
# path (tests/test_envs.py checks the pins against envs/requirements.txt).
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - pip
  - libusb
  - pip:
      - --extra-index-url https://download.pytorch.org/whl/cpu
      - torch==2.13.0
      - snakemake==9.27.1
      - snakemake-executor-plugin-slurm==2.8.0
      - pycolmap==4.2.1
      - opencv-python-headless==5.1.0.95
      - open3d==0.20.0
      - trimesh==5.2.5
      - numpy==2.4.6
      - scipy==1.17.1
      - pandas==3.1.2
      - pyarrow==26.0.1
      - albumentations==2.0.8
      - kornia==0.9.2
      - matplotlib==3.11.2
      - pillow==13.0.0
      - tqdm==4.70.1
      - jsonschema==4.26.0
      - PyYAML==6.0.4
