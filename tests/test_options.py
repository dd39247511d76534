"""Stage options: the schema's defaults are the dataclasses' defaults, and the configs validate.

Every stage reads its config section through ``XOptions.from_config``; the defaults are written
once, as dataclass field defaults, and the schema (which Snakemake uses to fill in missing keys)
must state the same values. config/config.yaml and config/paper.yaml state every key for the
reader to see; where they differ from the defaults, the override is listed here on purpose.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jsonschema
import pytest
import yaml

from endodepth.evaluation.ct import CtOptions
from endodepth.evaluation.fold import DenseTruthOptions
from endodepth.evaluation.fusion import FusionOptions
from endodepth.evaluation.imlop import ImlopOptions
from endodepth.evaluation.prediction import PredictionOptions
from endodepth.inference import InferenceOptions
from endodepth.learning.model import ModelOptions
from endodepth.learning.training import TrainingOptions
from endodepth.synthetic.checkerboard import Board
from endodepth.synthetic.dataset import (
    EndoscopeOptions,
    LightOptions,
    SyntheticOptions,
    TissueOptions,
    subject_section,
)
from endodepth.training_data.calibration import CalibrationOptions
from endodepth.training_data.point_filter import PointFilterOptions
from endodepth.training_data.sfm import SfmOptions
from endodepth.training_data.sparse_data import SparseDataOptions
from endodepth.training_data.undistortion import UndistortionOptions
from endodepth.training_data.visibility import VisibilityOptions

ROOT = Path(__file__).parents[1]
SCHEMA = yaml.safe_load((ROOT / "workflow/schemas/config.schema.yaml").read_text())
OPTIONS = {
    cls.section: cls
    for cls in [
        SyntheticOptions,
        Board,
        EndoscopeOptions,
        LightOptions,
        TissueOptions,
        CalibrationOptions,
        UndistortionOptions,
        SfmOptions,
        PointFilterOptions,
        VisibilityOptions,
        SparseDataOptions,
        ModelOptions,
        TrainingOptions,
        PredictionOptions,
        InferenceOptions,
        DenseTruthOptions,
        CtOptions,
        FusionOptions,
        ImlopOptions,
    ]
}
# Keys with a default that belong to no stage's options: how the study's Table I scales the
# predictions, passed as is to the study rule; the per-subject looks of the synthetic subjects,
# laid over the section for each subject before its options are built
# (``endodepth.synthetic.dataset.subject_section``).
PLAIN_KEYS = {
    "study.scaling",
    "study.name",
    "study.train_threads",
    "study.seeds",
    "study.comparisons",
    "synthetic.subjects",
}
# Where the default configuration (2-core CPU) deliberately departs from the defaults (the
# paper's values): a smaller network and a shorter training with Adam; see the comments in config.yaml.
CONFIG_OVERRIDES = {
    "model.first_channels": 32,
    "model.down_layers": [2, 2, 2, 2, 2],
    "model.bottleneck_layers": 2,
    "model.up_layers": [2, 2, 2, 2, 2],
    "model.output": "disparity",
    "training.epochs": 10,
    "training.pairs_per_epoch": 256,
    "training.validation_pairs": 64,
    "training.lambda_2_switch_epoch": 3,
    "training.lr_half_cycle_steps": 40,
    "model.growth": 8,
    "training.optimizer": "adam",
    "training.lr_min": 2.0e-5,
    "training.lr_max": 2.0e-4,
    "study.comparisons": [["sfl+dcl", "sfl"], ["sfl+dcl", "photometric-l1"]],
}
# The paper-scale configuration: paper resolution and more data-loader workers on a GPU.
PAPER_OVERRIDES = {
    "sparse_data.height": 256,
    "sparse_data.width": 320,
    "training.num_workers": 4,
    "training.log_every_s": 60,
    "study.comparisons": CONFIG_OVERRIDES["study.comparisons"],
}


def schema_sections(node: dict, path: str = ""):
    """Yield ``(path, properties)`` of every object in the schema that has properties."""
    for key, child in node.get("properties", {}).items():
        child_path = f"{path}.{key}" if path else key
        if "properties" in child:
            yield child_path, child["properties"]
            yield from schema_sections(child, child_path)


def schema_defaults(properties: dict) -> dict:
    """The section dict that the schema's defaults give (nested sections recursively)."""
    return {
        key: schema_defaults(p["properties"]) if "properties" in p else p["default"]
        for key, p in properties.items()
    }


def flat(values: dict, path: str = "") -> dict:
    """``{"a.b.c": value}`` of a nested config dict."""
    items = {}
    for key, value in values.items():
        child = f"{path}.{key}" if path else key
        items |= flat(value, child) if isinstance(value, dict) else {child: value}
    return items


@pytest.mark.parametrize("section", sorted(OPTIONS))
def test_schema_keys_and_defaults_are_the_dataclass_fields_and_defaults(section):
    properties = {
        key: p
        for key, p in dict(schema_sections(SCHEMA))[section].items()
        if f"{section}.{key}" not in PLAIN_KEYS
    }
    cls = OPTIONS[section]
    assert set(properties) == {field.name for field in dataclasses.fields(cls)}, section
    for key, p in properties.items():
        assert "properties" in p or "default" in p, f"{section}.{key} has no schema default"
    assert cls.from_config(schema_defaults(properties)) == cls()


def test_every_schema_default_belongs_to_a_stage_options_class():
    owned = set()
    for path, properties in schema_sections(SCHEMA):
        for key, p in properties.items():
            if "default" in p:
                owned.add(f"{path}.{key}")
                assert path in OPTIONS or f"{path}.{key}" in PLAIN_KEYS, f"{path}.{key}"
    assert PLAIN_KEYS <= owned


@pytest.mark.parametrize(
    "name, overrides", [("config.yaml", CONFIG_OVERRIDES), ("paper.yaml", PAPER_OVERRIDES)]
)
def test_configs_validate_and_state_the_defaults_but_for_the_listed_overrides(name, overrides):
    config = yaml.safe_load((ROOT / "config" / name).read_text())
    jsonschema.Draft202012Validator(SCHEMA).validate(config)
    defaults = {}
    for path, properties in schema_sections(SCHEMA):
        defaults |= {f"{path}.{k}": p["default"] for k, p in properties.items() if "default" in p}
    stated = flat(config)
    differ = {
        key: stated[key] for key in defaults if key in stated and stated[key] != defaults[key]
    }
    assert differ == overrides
    for section, cls in OPTIONS.items():
        values = config
        for part in section.split("."):
            values = values[part]
        cls.from_config({k: v for k, v in values.items() if f"{section}.{k}" not in PLAIN_KEYS})


def test_an_unknown_key_is_named_with_its_section():
    with pytest.raises(ValueError, match=r"synthetic\.board: unknown key\(s\) \['square'\]"):
        SyntheticOptions.from_config({"board": {"square": 2.0}})
    with pytest.raises(ValueError, match=r"config section visibility: .*'ranges'"):
        VisibilityOptions.from_config({"ranges": 30})


def test_from_config_gives_tuples_and_nested_options():
    options = SyntheticOptions.from_config({"board": {"inner_corners": [7, 6]}, "frames": 50})
    assert options.board == Board(inner_corners=(7, 6))
    assert options.frames == 50 and options.width == 320
    assert CalibrationOptions.from_config({"min_views": 5}).detector == "classic"
    assert TrainingOptions.from_config({"frame_interval": [2, 6]}).frame_interval == (2, 6)


def test_a_subject_look_replaces_the_section_key_by_key():
    section = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())["synthetic"]
    dev3 = SyntheticOptions.from_config(subject_section(section, "dev3"))
    assert (dev3.width, dev3.anatomy, dev3.endoscope.k1) == (400, "colon", (-0.42, -0.34))
    assert dev3.frames == section["frames"] and dev3.board == Board()
    partial = {"subjects": {"s": {"light": {"specular": 0.2}}}} | {"light": {"shininess": 9.0}}
    light = SyntheticOptions.from_config(subject_section(partial, "s")).light
    assert (light.specular, light.shininess) == (0.2, 9.0)
    assert SyntheticOptions.from_config(subject_section(section, "patient1")) == (
        SyntheticOptions.from_config(subject_section(section, "any other name"))
    )
