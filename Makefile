# make run   sets up .venv and runs the main job on the embedded synthetic dataset
# make test  sets up .venv, checks formatting and lint, and runs the tests
# make test-cluster  sets up a single-node Slurm here (root, Debian: envs/slurm-local.sh) and
#                    runs the workflow through profiles/slurm (tests/test_workflow_cluster.py)
BIN := .venv/bin
TARGET ?= results/fold_patient4/eval.csv
CORES ?= 2

.PHONY: setup run test lint test-cluster

setup: .venv/.installed

.venv/.installed: envs/setup.sh envs/requirements.txt pyproject.toml
	bash envs/setup.sh
	touch $@

run: setup
	$(BIN)/snakemake --cores $(CORES) $(TARGET)

lint: setup
	$(BIN)/ruff check src tests workflow bench
	$(BIN)/ruff format --check src tests workflow bench
	$(BIN)/snakefmt --check workflow
	$(BIN)/snakemake --lint

test: lint
	$(BIN)/pytest

test-cluster: setup
	bash envs/slurm-local.sh
	$(BIN)/pytest -m cluster -s tests/test_workflow_cluster.py
