"""The ``--set KEY=VALUE`` option of the SfM benchmarks (``sfm_real.py``, ``sfm_synthetic.py``,
``sfm_determinism.py``)."""

from __future__ import annotations

import argparse

import yaml


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE``, repeatable: one ``sfm`` config key with a YAML value."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")


def sfm_overrides(items: list[str]) -> dict:
    """``["clahe_clip_limit=0", ...]`` -> ``{"clahe_clip_limit": 0, ...}`` (YAML values)."""
    return {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in items)}
