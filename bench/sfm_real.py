"""SfM on real frames against the authors' SfM (issue 10 targets; docs/training-data.md).

Runs the workflow's SfM (:func:`endodepth.training_data.sfm.reconstruct_frames`, through
:func:`endodepth.evaluation.sfm_reference.measure_sfm`) on the 35 real in-vivo sinus frames of
``../shared/data/real_sinus_dev/`` (frames as given, their intrinsics and mask) and prints one
JSON row: models, registered frames, camera path error after a similarity fit against
motion.yaml (% of the path length), points after the project's point filter, wall time.
Targets: 35 of 35 frames in one model, path error < 2 %, >= 1,000 filtered points, < 120 s.

    python bench/sfm_real.py [--folder DIR] [--width 480] [--frames 20] [--set key=value ...]

``--set`` overrides an ``sfm`` option (YAML value), e.g. ``--set clahe_clip_limit=0``, so
that one command measures one setting; ``--width`` resizes the frames first (intrinsics by the
pixel-centre rule of :func:`endodepth.evaluation.sfm_reference.resize_frames`); ``--frames N``
takes the first N frames only (the path is then compared on those).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

from fold import add_set_option, sfm_overrides

from endodepth.evaluation.sfm_reference import measure_sfm, read_reference, resize_frames
from endodepth.training_data.sfm import SfmOptions

FOLDER = Path(__file__).parents[1] / "../shared/data/real_sinus_dev"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=FOLDER)
    parser.add_argument("--width", type=int, default=0, help="resize frames first (0: as given)")
    parser.add_argument("--frames", type=int, default=0, help="first frames only (0: all)")
    parser.add_argument("--threads", type=int, default=2)
    add_set_option(parser)
    arguments = parser.parse_args()
    overrides = sfm_overrides(arguments.set)
    options = SfmOptions.from_config(overrides)
    reference = read_reference(arguments.folder)
    if arguments.frames:
        names = reference.image_names[: arguments.frames]
        reference = dataclasses.replace(reference, image_names=names)
    with tempfile.TemporaryDirectory(prefix="sfm-real-") as work:
        if arguments.width:
            reference = resize_frames(reference, arguments.width, Path(work))
        result = measure_sfm(reference, options, threads=arguments.threads)
    print(json.dumps({"width": arguments.width, **overrides, **result}))


if __name__ == "__main__":
    main()
