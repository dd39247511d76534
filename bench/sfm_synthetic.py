"""SfM settings on the embedded synthetic videos against their true camera paths.

Runs :func:`endodepth.training_data.sfm.reconstruct_frames` on the undistorted frames of finished
videos (``<results>/videos/<video>/undistorted``) and prints one JSON row per video:
registered fraction, models, camera path error after a similarity fit against the truth
(``<results>/synthetic/<video>/truth``; % of the true path length), points, wall time. Used to
check that a setting chosen for real tissue keeps every synthetic video 100 % registered with
a path error <= 1 %; choose settings on the development videos, not on patient4 (the reported
test fold).

    python bench/sfm_synthetic.py --results /work/baseline/results \
        --videos patient1 patient2 patient3 patient5 cadaver1 [--set key=value ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from sfm_overrides import add_set_option, sfm_overrides

from endodepth.evaluation.sfm_reference import path_error_percent
from endodepth.geometry import invert
from endodepth.synthetic.truth import read_truth
from endodepth.training_data.sfm import SfmOptions, read_model, reconstruct_frames
from endodepth.training_data.undistortion import read_undistorted


def undistorted_K(folder) -> np.ndarray:
    """``K`` of an undistorted folder; runs older than ``camera.json`` with ``K`` (such as
    /work/baseline) stored ``fx, fy, cx, cy``."""
    description = json.loads(folder.camera_path.read_text())
    if "K" in description:
        return folder.camera().K
    fx, fy, cx, cy = (description[key] for key in ("fx", "fy", "cx", "cy"))
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def measure_video(results: Path, video: str, options: SfmOptions, threads: int) -> dict:
    folder = read_undistorted(results / "videos" / video / "undistorted")
    truth = read_truth(results / "synthetic" / video / "truth")
    with tempfile.TemporaryDirectory(prefix="sfm-synthetic-") as work:
        start = time.perf_counter()
        quality = reconstruct_frames(
            folder.images,
            folder.image_names(),
            folder.mask_path,
            undistorted_K(folder),
            Path(work) / "sfm",
            options,
            threads=threads,
            source=video,
        )
        seconds = time.perf_counter() - start
        model = read_model(Path(work) / "sfm")
    chosen = quality[quality["chosen"]].iloc[0]
    true_poses = truth.cam_from_world[np.searchsorted(truth.frames, model.frame_index)]
    return {
        "video": video,
        "registered_fraction": float(chosen["registered_fraction"]),
        "models": int(chosen["models"]),
        "attempts": int(quality["attempt"].nunique()),
        "path_error_percent": path_error_percent(
            invert(model.cam_from_world)[:, :3, 3], invert(true_poses)[:, :3, 3]
        ),
        "points": int(chosen["points"]),
        "mean_track_length": float(chosen["mean_track_length"]),
        "problems": chosen["problems"],
        "extraction_s": float(chosen["extraction_s"]),
        "matching_s": float(chosen["matching_s"]),
        "mapping_s": float(chosen["sfm_s"] - chosen["matching_s"]),
        "sfm_s": seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results"))
    parser.add_argument("--videos", nargs="+", required=True)
    parser.add_argument("--threads", type=int, default=2)
    add_set_option(parser)
    arguments = parser.parse_args()
    overrides = sfm_overrides(arguments.set)
    options = SfmOptions.from_config(overrides)
    for video in arguments.videos:
        row = measure_video(arguments.results, video, options, arguments.threads)
        print(json.dumps({**overrides, **row}), flush=True)


if __name__ == "__main__":
    main()
