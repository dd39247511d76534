"""SfM time and accuracy with pycolmap options that `SfmOptions` does not expose.

    python bench/sfm_colmap_options.py --videos cadaver1 --variants base bf_matcher ba1

Runs :func:`bench.sfm_synthetic.measure_video` (the `sfm` section of ``--config``, one thread)
on finished synthetic videos of ``--results`` once per variant and prints one JSON row each.
A variant sets attributes on the pycolmap option objects that
:mod:`endodepth.training_data.sfm` builds (:data:`VARIANTS`: the constructors are wrapped for
the run), to find out whether a COLMAP or GLOMAP setting is worth a key of its own. Choose on
the validation video cadaver1, not on patient4 (the reported test fold).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap)
import pycolmap
import yaml
from sfm_synthetic import measure_video

from endodepth.training_data.sfm import SfmOptions

ROOT = Path(__file__).resolve().parents[1]
Setting = tuple[str, Callable[[object], None]]

VARIANTS: dict[str, list[Setting]] = {
    "base": [],
    "bf_matcher": [
        ("FeatureMatchingOptions", lambda o: setattr(o.sift, "cpu_brute_force_matcher", True))
    ],
    "orientations1": [
        ("FeatureExtractionOptions", lambda o: setattr(o.sift, "max_num_orientations", 1))
    ],
    "octaves3": [("FeatureExtractionOptions", lambda o: setattr(o.sift, "num_octaves", 3))],
    "ransac1000": [("TwoViewGeometryOptions", lambda o: setattr(o.ransac, "max_num_trials", 1000))],
    "ba2": [("GlobalPipelineOptions", lambda o: setattr(o.mapper, "ba_num_iterations", 2))],
    "ba1": [("GlobalPipelineOptions", lambda o: setattr(o.mapper, "ba_num_iterations", 1))],
}
ORIGINALS = {
    name: getattr(pycolmap, name) for settings in VARIANTS.values() for name, _ in settings
}


def wrapped(constructor: Callable, change: Callable[[object], None]) -> Callable:
    """``constructor`` whose options get ``change`` applied."""

    def make(*args, **kwargs):
        options = constructor(*args, **kwargs)
        change(options)
        return options

    return make


def apply(settings: list[Setting]) -> None:
    """Restore pycolmap's constructors, then wrap those that ``settings`` change."""
    for name, constructor in ORIGINALS.items():
        setattr(pycolmap, name, constructor)
    for name, change in settings:
        setattr(pycolmap, name, wrapped(getattr(pycolmap, name), change))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    parser.add_argument("--videos", nargs="+", default=["cadaver1"])
    parser.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["base"])
    args = parser.parse_args()
    options = SfmOptions.from_config(yaml.safe_load(args.config.read_text())["sfm"])
    for video in args.videos:
        for variant in args.variants:
            apply(VARIANTS[variant])
            row = {"variant": variant} | measure_video(args.results, video, options, threads=1)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
