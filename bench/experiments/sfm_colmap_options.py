"""SfM time and accuracy with pycolmap options that `SfmOptions` does not expose.

    python bench/experiments/sfm_colmap_options.py --videos cadaver1 --variants base bf_matcher ba1

Runs ``measure_video`` of ``bench/sfm_synthetic.py`` (the ``sfm`` section of ``--config`` with
the video's camera-sheet options, one thread) on finished synthetic videos under ``--root``
(the workflow's working directory, default the repository root) once per variant and prints one
JSON row each. A variant sets attributes on the pycolmap option objects that
:mod:`endodepth.training_data.sfm` builds (:data:`VARIANTS`: pycolmap's constructors are
replaced by wrapping ones for the run, a monkeypatch), to find out whether a COLMAP or GLOMAP
setting is worth a key of its own. One thread on purpose: in the deterministic mode the
matching then runs in this process; on more threads it runs in spawned processes, which the
wrapping does not reach. Development videos only, as ``bench/sfm_synthetic.py``
(docs/protocol.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap)
import pycolmap
import yaml

from endodepth.training_data.sfm import SfmOptions, camera_section

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/, for its modules (README.md)
from fold import (  # noqa: E402
    add_final_evaluation_option,
    add_root_option,
    development_only,
    read_config_sheet,
    video_sheet,
)
from sfm_synthetic import measure_video  # noqa: E402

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
    add_root_option(parser)
    parser.add_argument("--config", type=Path, help="default: ROOT/config/config.yaml")
    parser.add_argument("--videos", nargs="+", default=["cadaver1"])
    parser.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["base"])
    add_final_evaluation_option(parser)
    args = parser.parse_args()
    config = yaml.safe_load((args.config or args.root / "config" / "config.yaml").read_text())
    sheet = video_sheet(config, args.root)
    cameras = read_config_sheet(config, "cameras", args.root)
    patients = sorted(set(sheet.loc[args.videos, "patient"]))
    development_only(config, patients, args.final_evaluation, args.root)
    for video in args.videos:
        camera = sheet.loc[video, "camera"]
        options = SfmOptions.from_config(camera_section(config["sfm"], cameras.loc[camera]))
        for variant in args.variants:
            apply(VARIANTS[variant])
            measured = measure_video(args.root / "results", video, camera, options, threads=1)
            print(json.dumps({"variant": variant} | measured), flush=True)


if __name__ == "__main__":
    main()
