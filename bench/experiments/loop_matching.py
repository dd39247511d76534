"""Loop pairs for SfM: a rendered video that goes in and comes back out (issue 10).

Renders the cavity of one synthetic subject (default: the validation subject cadaver1) along a
round trip (:func:`endodepth.synthetic.trajectory.make_trajectory` with ``round_trip``): the way
back sees the tissue of the way in from other poses, far apart in frame order. The frames are
rendered through a distortion-free camera, so SfM runs on them as given. Then SfM with the
``sfm`` options given (``--set``, as in ``sfm_real.py``) and one JSON row: frames registered,
models, camera path error after a similarity fit against the true path (% of the path length),
points after the point filter, mean track length, wall time per phase.

    python bench/experiments/loop_matching.py --set first_octave=0 [--subject cadaver1] [--frames 200] \
        [--set quadratic_overlap=false]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from endodepth.camera import fov_mask
from endodepth.evaluation.sfm_reference import ReferenceSfm, measure_sfm
from endodepth.geometry import invert
from endodepth.synthetic.anatomy import make_anatomy
from endodepth.synthetic.dataset import SyntheticOptions, subject_generators
from endodepth.synthetic.endoscope import make_endoscope
from endodepth.synthetic.render import Light, Renderer
from endodepth.synthetic.sensor import Sensor
from endodepth.synthetic.texture import make_slopes, make_texture
from endodepth.synthetic.trajectory import make_trajectory
from endodepth.training_data.sfm import SfmOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/, for its modules (README.md)
from fold import add_set_option, sfm_overrides  # noqa: E402


def render_round_trip(subject: str, frames: int, folder: Path) -> ReferenceSfm:
    """Render ``frames`` PNGs of ``subject``'s cavity along a round trip into ``folder``."""
    options = SyntheticOptions()
    rng = subject_generators(options.seed, subject)
    anatomy = make_anatomy(rng["anatomy"])
    texture = make_texture(rng["texture"], anatomy.length)
    camera = make_endoscope(rng["endoscope"], options.width, options.height)
    camera = dataclasses.replace(camera, distortion=(0.0,) * 5)
    cam_from_world = make_trajectory(
        rng["trajectory"], anatomy, frames, options.mean_step_mm, round_trip=True
    )
    renderer = Renderer(
        anatomy, texture, camera, Light(), make_slopes(rng["relief"], anatomy.length)
    )
    sensor = Sensor(camera)
    names = [f"{index:06d}.png" for index in range(frames)]
    for name, pose in zip(names, cam_from_world, strict=True):
        frame = sensor.capture(renderer.render(pose).radiance, rng["video_noise"])
        if not cv2.imwrite(str(folder / name), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {folder / name}")
    mask_path = folder.parent / "mask.png"
    if not cv2.imwrite(str(mask_path), fov_mask(camera).astype(np.uint8) * 255):
        raise OSError(f"could not write {mask_path}")
    return ReferenceSfm(
        folder=folder,
        image_names=names,
        K=camera.K,
        mask_path=mask_path,
        frame_index=np.arange(frames),
        centres=invert(cam_from_world)[:, :3, 3],
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subject", default="cadaver1")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    add_set_option(parser)
    arguments = parser.parse_args()
    overrides = sfm_overrides(arguments.set)
    with tempfile.TemporaryDirectory(prefix="loop-matching-") as work:
        frames = Path(work) / "frames"
        frames.mkdir()
        start = time.perf_counter()
        reference = render_round_trip(arguments.subject, arguments.frames, frames)
        render_s = time.perf_counter() - start
        result = measure_sfm(reference, SfmOptions.from_config(overrides), arguments.threads)
    row = {"subject": arguments.subject, **overrides, "render_s": render_s, **result}
    print(json.dumps(row))


if __name__ == "__main__":
    main()
