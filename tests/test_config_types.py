"""Config values typed by the schema before validation (``endodepth.config_types``): the nested
``--config`` values that Snakemake hands over as strings."""

import shutil
import subprocess
import sys

import jsonschema
import pytest
import yaml
from workflow_runner import REPOSITORY

from endodepth.config_types import coerce_config_types

SCHEMA = yaml.safe_load((REPOSITORY / "workflow/schemas/config.schema.yaml").read_text())


def test_nested_strings_become_the_schemas_types():
    given = {
        "undistort": {"processing_width": "480"},
        "sfm": {"first_octave": "-1", "deterministic": "false", "clahe_clip_limit": "2.5"},
        "training": {"lr_max": "1e-4", "depth_scaling_min_relative_depth": "null"},
        "model": {"down_layers": ["1", "2"]},
    }
    coerced = coerce_config_types(given, SCHEMA)
    assert coerced == {
        "undistort": {"processing_width": 480},
        "sfm": {"first_octave": -1, "deterministic": False, "clahe_clip_limit": 2.5},
        "training": {"lr_max": 1e-4, "depth_scaling_min_relative_depth": None},
        "model": {"down_layers": [1, 2]},
    }
    assert type(coerced["undistort"]["processing_width"]) is int
    assert given["undistort"] == {"processing_width": "480"}  # the input is left as it was


def test_strings_the_schema_admits_stay_strings():
    given = {"training": {"autocast": "off", "device": "cpu"}, "videos": "config/1.tsv"}
    assert coerce_config_types(given, SCHEMA) == given


def test_a_string_of_the_wrong_type_stays_for_validation_to_name():
    coerced = coerce_config_types({"undistort": {"processing_width": "wide"}}, SCHEMA)
    assert coerced == {"undistort": {"processing_width": "wide"}}
    schema = {"properties": {"n": {"type": "integer"}, "x": {"type": "number"}}}
    assert coerce_config_types({"n": "2.5", "x": "true", "other": "3"}, schema) == {
        "n": "2.5",
        "x": "true",
        "other": "3",
    }
    with pytest.raises(jsonschema.ValidationError, match="'2.5' is not of type 'integer'"):
        jsonschema.validate(coerce_config_types({"n": "2.5"}, schema), schema)


def test_additional_properties_schema_applies_to_each_value():
    schema = {"additionalProperties": {"properties": {"k": {"type": ["boolean", "null"]}}}}
    given = {"a": {"k": "true"}, "b": {"k": "~"}}
    assert coerce_config_types(given, schema) == {"a": {"k": True}, "b": {"k": None}}


def test_values_already_typed_are_unchanged():
    config = yaml.safe_load((REPOSITORY / "config/config.yaml").read_text())
    assert coerce_config_types(config, SCHEMA) == config


def dry_run_with(tmp_path, *config: str) -> subprocess.CompletedProcess:
    """``snakemake -n --config CONFIG`` on a copy of the test configuration ``.test/``, from the
    repository root."""
    shutil.copytree(REPOSITORY / ".test/config", tmp_path / "config")
    command = [sys.executable, "-m", "snakemake", "-n", "--directory", str(tmp_path)]
    return subprocess.run(
        [*command, "--config", *config], capture_output=True, text=True, cwd=REPOSITORY
    )


def test_snakemake_accepts_nested_config_values(tmp_path):
    nested = ["undistort={processing_width: 480}", "sfm={first_octave: -1, deterministic: no}"]
    result = dry_run_with(tmp_path, *nested, "training={lr_max: 1e-4, channels_last: false}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "rule undistort:" in result.stdout


def test_snakemake_names_a_nested_value_of_the_wrong_type(tmp_path):
    result = dry_run_with(tmp_path, "undistort={processing_width: wide}")
    assert result.returncode != 0
    assert "'wide' is not of type 'integer', 'null'" in result.stdout + result.stderr
