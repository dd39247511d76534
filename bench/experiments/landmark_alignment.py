"""The CT evaluation's landmark alignment with the landmark depth limit on and off, and with one
bad landmark per frame: how often a landmark is left out, initial and final residual and TRE.

    python bench/experiments/landmark_alignment.py --results results --video cadaver1 \
        --predictions results/fold_patient4/predictions/cadaver1.npz [--register]

Three landmark sets of the synthetic video, all picked by ``pick_landmarks`` with the
synthesize rule's own random generator and options:

- ``limit on``: the video's ``landmarks.csv`` (near tissue, ``landmark_max_depth_ratio``);
- ``limit off``: picked again without the depth limit (any visible tissue within the radius);
- ``one bad``: ``limit on`` with landmark 0 of every frame picked on the wrong tissue, its CT
  point moved 10 mm in a random direction and put back on the surface.

For each set, with every landmark and with the leave-one-out choice
(``evaluation.ct.landmark_leave_one_out``), it prints one JSON row: the share of frames with a
landmark left out and with the bad one left out (``one bad``), the mean initial TRE and the
mean of the frames' median cloud-to-surface distance after the initial alignment.
``--register`` also runs IMLOP from each initial alignment (``ct_evaluation``, as the
``evaluate_ct`` rule does) and adds the mean residual, TRE and converged share. Choose on the
validation subject, not on the reported test fold (docs/training.md, "Tuning protocol").
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import json  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import yaml  # noqa: E402
from ct_registration import ct_parser  # noqa: E402

from endodepth.camera import read_camera  # noqa: E402
from endodepth.evaluation.ct import (  # noqa: E402
    CtOptions,
    landmark_points,
    oriented_cloud,
    read_landmarks,
    read_surface,
    robust_initial_alignment,
    sample_uniform,
    target_registration_error,
    true_points,
)
from endodepth.evaluation.fold import (  # noqa: E402
    ct_evaluation,
    landmarks_to_training_grid,
    load_truth_on_grid,
)
from endodepth.evaluation.imlop import ImlopOptions, Surface  # noqa: E402
from endodepth.evaluation.prediction import load_predictions  # noqa: E402
from endodepth.geometry import invert  # noqa: E402
from endodepth.synthetic.dataset import SyntheticOptions, subject_generators  # noqa: E402
from endodepth.synthetic.landmarks import evaluation_frames, pick_landmarks  # noqa: E402
from endodepth.synthetic.render import make_scene  # noqa: E402
from endodepth.synthetic.truth import read_truth  # noqa: E402
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video  # noqa: E402

BAD_OFFSET_MM = 10.0


def landmark_sets(subject: Path, name: str, synthetic: SyntheticOptions, surface: Surface):
    """The three landmark tables of the module docstring."""
    truth = read_truth(subject / "truth")
    scene = make_scene(surface.vertices, surface.triangles)
    unlimited = pick_landmarks(
        subject_generators(synthetic.seed, name)["landmarks"],
        scene,
        read_camera(subject / "truth" / "camera.json"),
        truth.cam_from_world,
        truth.depth,
        evaluation_frames(len(truth.frames), synthetic.landmark_frames),
        synthetic.landmarks_per_frame,
        synthetic.landmark_pixel_noise_px,
        synthetic.landmark_surface_noise_mm,
        max_depth_ratio=np.inf,
    )
    limited = read_landmarks(subject / "landmarks.csv")
    bad = limited.copy()
    first = bad["landmark"] == 0
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(int(first.sum()), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    moved = bad.loc[first, ["x_mm", "y_mm", "z_mm"]].to_numpy() + BAD_OFFSET_MM * directions
    bad.loc[first, ["x_mm", "y_mm", "z_mm"]] = surface.closest(moved)[0]
    return {"limit on": limited, "limit off": unlimited, "one bad": bad}


def initial_rows(depth, frames, grid, truth, surface, landmarks, options: CtOptions):
    """Per frame: the alignment's choice, initial TRE and median surface distance."""
    position = {int(frame): j for j, frame in enumerate(frames.frame_index)}
    rows = []
    for frame, picks in landmarks.groupby("frame"):
        j = position.get(int(frame))
        if j is None:
            continue
        points, _, pixels = oriented_cloud(depth[j], frames.K, frames.mask)
        chosen = sample_uniform(len(points), options.n_points, options.seed + int(frame))
        points, pixels = points[chosen], pixels[chosen]
        uv = landmarks_to_training_grid(picks[["u", "v"]].to_numpy(np.float64), grid)
        alignment = robust_initial_alignment(
            landmark_points(depth[j], frames.K, uv),
            picks[["x_mm", "y_mm", "z_mm"]].to_numpy(np.float64),
            surface,
            points,
            options.landmark_leave_one_out,
        )
        places = true_points(truth[0][j], frames.K, invert(truth[1][j]), pixels)
        left_out = alignment.left_out
        rows.append(
            {
                "left_out": left_out is not None,
                "left_out_bad": left_out is not None and int(picks["landmark"].iloc[left_out]) == 0,
                "initial_tre_mm": target_registration_error(
                    alignment.similarity.apply(points), places
                ),
                "median_distance_mm": alignment.median_distance_mm,
            }
        )
    return pd.DataFrame(rows)


def main() -> None:
    parser = ct_parser(__doc__.splitlines()[0])
    parser.add_argument("--register", action="store_true")
    arguments = parser.parse_args()
    config = yaml.safe_load(arguments.config.read_text())
    depth = load_predictions(arguments.predictions)["depth"]
    sparse = arguments.results / "videos" / arguments.video / "sparse"
    frames, grid = load_sparse_video(sparse), load_sparse_grid(sparse)
    subject = arguments.results / "synthetic" / arguments.video
    truth = load_truth_on_grid(subject / "truth", grid, frames.frame_index)
    surface = read_surface(subject / "ct_surface.ply", threads=1)
    synthetic = SyntheticOptions.from_config(config["synthetic"])
    ct_options = CtOptions.from_config(config["evaluation"]["ct"])
    imlop = ImlopOptions.from_config(config["imlop"])
    for case, landmarks in landmark_sets(subject, arguments.video, synthetic, surface).items():
        for leave_one_out in (False, True):
            options = replace(ct_options, landmark_leave_one_out=leave_one_out)
            table = initial_rows(depth, frames, grid, truth, surface, landmarks, options)
            row = {"video": arguments.video, "landmarks": case, "leave_one_out": leave_one_out}
            row |= {
                "frames": len(table),
                "left_out_share": float(table["left_out"].mean()),
                "left_out_bad_share": float(table["left_out_bad"].mean()),
                "initial_tre_mm": float(table["initial_tre_mm"].mean()),
                "initial_median_distance_mm": float(table["median_distance_mm"].mean()),
            }
            if arguments.register:
                _, results = ct_evaluation(
                    arguments.video, depth, frames, grid, surface, landmarks, options, imlop, truth
                )
                outcomes = list(results.values())
                row |= {
                    "residual_mm": float(np.mean([r.residual_mm for r in outcomes])),
                    "tre_mm": float(np.mean([r.tre_mm for r in outcomes])),
                    "converged": float(np.mean([r.registration.converged for r in outcomes])),
                }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
