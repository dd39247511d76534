"""Reproducibility and price of SfM's deterministic mode (``sfm.deterministic``, docs/training-data.md).

Reconstructs the same undistorted video ``--repeats`` times in each of three modes, taking
turns (so that a change of the machine's load falls on all): deterministic on one thread,
deterministic on ``--threads`` (extraction on all of them, matching and mapping on one) and
not deterministic on ``--threads``. Prints one row per run: the mode, wall and CPU seconds (all
threads), registered frames, points, and a fingerprint (SHA-1 of the point coordinates and the
camera poses, as :func:`endodepth.training_data.sfm.read_model` reads them). Identical
fingerprints mean identical models: within a mode, and between the two deterministic modes.
``--set`` overrides an ``sfm`` option (YAML value), e.g. ``--set first_octave=0`` as
``config/config.yaml`` has it. The folder is an undistorted video (run from the workflow's
working directory after ``undistort``) or a folder in the authors' layout, the real frames::

    python bench/sfm_determinism.py results/videos/patient1/undistorted --frames 40 --repeats 3
    python bench/sfm_determinism.py ../shared/data/real_sinus_dev --repeats 2
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from fold import add_set_option, sfm_overrides

from endodepth.evaluation.sfm_reference import read_reference
from endodepth.training_data.sfm import SfmOptions, read_model, reconstruct_frames
from endodepth.training_data.undistortion import read_undistorted


def fingerprint(model_folder: Path) -> str:
    """SHA-1 (first 12 hex digits) of a model's point coordinates and camera poses."""
    model = read_model(model_folder)
    digest = hashlib.sha1(model.points[["x", "y", "z"]].to_numpy().tobytes())
    digest.update(model.cam_from_world.tobytes())
    return digest.hexdigest()[:12]


def frames_of(folder: Path) -> tuple[Path, list[str], Path, np.ndarray]:
    """Image folder, frame names, mask and ``K: (3, 3)`` of an undistorted video folder, or of a
    folder in the authors' layout (``../shared/data/real_sinus_dev``)."""
    if (folder / "camera_intrinsics_per_view").exists():
        reference = read_reference(folder)
        return reference.folder, reference.image_names, reference.mask_path, reference.K
    undistorted = read_undistorted(folder)
    return (
        Path(undistorted.images),
        undistorted.image_names(),
        Path(undistorted.mask_path),
        undistorted.camera().K,
    )


def run(video: tuple, frames: int, options: SfmOptions, threads: int) -> dict:
    """One reconstruction of the first ``frames`` frames of ``video`` (:func:`frames_of`): time,
    size, fingerprint."""
    images, names, mask, K = video
    with tempfile.TemporaryDirectory(prefix="sfm-determinism-") as work:
        start, cpu_start = time.perf_counter(), time.process_time()
        quality = reconstruct_frames(
            images,
            names[:frames],
            mask,
            K,
            Path(work) / "sfm",
            options,
            threads=threads,
        )
        seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
        chosen = quality[quality["chosen"]].iloc[0]
        return {
            "wall_s": round(seconds, 1),
            "cpu_s": round(cpu_seconds, 1),
            "attempts": len(quality),
            "registered": int(chosen["registered"]),
            "points": int(chosen["points"]),
            "fingerprint": fingerprint(Path(work) / "sfm"),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="an undistorted video folder, or the real frames")
    parser.add_argument("--frames", type=int, default=40, help="first frames to reconstruct")
    parser.add_argument("--repeats", type=int, default=3, help="runs per mode")
    parser.add_argument(
        "--threads", type=int, default=2, help="threads of the multi-threaded modes"
    )
    add_set_option(parser)
    args = parser.parse_args()
    overrides = sfm_overrides(args.set)
    video = frames_of(args.folder)
    modes = {
        "deterministic, 1 thread": (True, 1),
        f"deterministic, {args.threads} threads": (True, args.threads),
        f"not deterministic, {args.threads} threads": (False, args.threads),
    }
    rows = []
    for repeat in range(args.repeats):
        for mode, (deterministic, threads) in modes.items():
            options = SfmOptions.from_config(overrides | {"deterministic": deterministic})
            row = run(video, args.frames, options, threads)
            rows.append({"mode": mode, "run": repeat, **row})
            print(rows[-1], flush=True)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False))
    summary = table.groupby("mode", sort=False).agg(
        wall_s_mean=("wall_s", "mean"),
        cpu_s_mean=("cpu_s", "mean"),
        distinct_models=("fingerprint", "nunique"),
        points=("points", lambda p: sorted(set(p))),
    )
    print(summary.to_string())


if __name__ == "__main__":
    main()
