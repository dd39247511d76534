"""The tuning benches choose on development data only (docs/protocol.md): a test patient is
refused unless the caller says the run is a final evaluation."""

import subprocess
import sys

import pytest
import yaml
from workflow_runner import REPOSITORY

sys.path.insert(0, str(REPOSITORY / "bench"))
from fold import development_only  # noqa: E402

CONFIG = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())


def test_development_patients_pass_and_test_patients_stop():
    development_only(CONFIG, ["cadaver1", "dev1", "dev3"], final_evaluation=False)
    with pytest.raises(SystemExit, match=r"\['patient4'\] are not development patients"):
        development_only(CONFIG, ["dev1", "patient4"], final_evaluation=False)
    development_only(CONFIG, ["patient4"], final_evaluation=True)


@pytest.mark.parametrize(
    "command",
    [
        ["bench/sfm_synthetic.py", "--videos", "patient2"],
        ["bench/training_variants.py", "--out", "unused", "--test", "patient5"],
    ],
)
def test_a_tuning_bench_refuses_a_test_patient_before_it_runs(command):
    result = subprocess.run(
        [sys.executable, *command], cwd=REPOSITORY, capture_output=True, text=True, timeout=300
    )
    assert result.returncode != 0
    assert "are not development patients" in result.stderr
    assert "--final-evaluation" in result.stderr
