"""What limits the fused model (docs/evaluation.md, section 7): depth, poses or scale drift.

For one synthetic video and one fold's predictions, fuses four variants with the options of
``evaluation.fusion`` and scores each against the CT surface (accuracy: mean and 95th
percentile vertex-to-CT distance, mm; completeness: share of the viewed CT region within
``completeness_mm``):

- ``predicted + sfm``: what the ``fuse`` rule does (both scalings; registered by IMLOP, also
  scored at the true pose of the SfM frame);
- ``true depth + sfm``: the true depth in place of the prediction, SfM poses (scaled and
  registered the same way): what the SfM poses and the registration leave;
- ``predicted + true poses``: the prediction brought to mm by one global scale (the median
  of true / predicted depth at the sparse points) and fused with the true poses, scored
  where it lies: what the depth prediction leaves;
- ``true depth + true poses``: the floor of the TSDF itself.

Also prints the spread of the per-frame Depth Scaling scales (scale drift). ``--sweep``
instead fuses the prediction with the true poses for ``max_depth_ratio`` 1.5 / 2 / 3 and
``truncation_voxels`` 4 / 8 (how the defaults were chosen, on the validation subject). Run
from the workflow's working directory once the predictions exist::

    python bench/experiments/fusion.py --fold patient4 --video cadaver1 [--sweep]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pandas as pd
import yaml

from endodepth.evaluation.ct import read_surface
from endodepth.evaluation.fold import load_truth_on_grid
from endodepth.evaluation.fusion import (
    FusionOptions,
    completeness,
    fuse,
    fusion_evaluation,
    fusion_grid,
    mesh_arrays,
    true_alignment,
    viewed_points,
)
from endodepth.evaluation.imlop import ImlopOptions
from endodepth.evaluation.prediction import PredictionOptions, load_predictions, sfm_scales
from endodepth.synthetic.render import make_scene
from endodepth.training_data.sparse_video import load_sparse_grid, load_sparse_video

SCORES = ["accuracy_mean_mm", "accuracy_p95_mm", "completeness"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--fold", default="patient4")
    parser.add_argument("--video", default="cadaver1")
    parser.add_argument("--config", default="config/config.yaml")
    parser.add_argument("--sweep", action="store_true", help="only the depth-range sweep")
    args = parser.parse_args()
    config = yaml.safe_load(open(args.config))
    options = FusionOptions.from_config(config["evaluation"]["fusion"])
    imlop = ImlopOptions.from_config(config["imlop"])
    subject = f"results/synthetic/{args.video}"
    video = load_sparse_video(f"results/videos/{args.video}/sparse")
    mapping = load_sparse_grid(f"results/videos/{args.video}/sparse")
    predictions = load_predictions(f"results/fold_{args.fold}/predictions/{args.video}.npz")
    true_depth, true_cam_from_ct = load_truth_on_grid(
        f"{subject}/truth", mapping, video.frame_index
    )
    surface = read_surface(f"{subject}/ct_surface.ply")
    landmarks = pd.read_csv(f"{subject}/landmarks.csv")
    rows = []

    def evaluated(label: str, depth: np.ndarray, scale: np.ndarray) -> None:
        table = fusion_evaluation(
            args.video,
            depth,
            scale,
            video,
            mapping,
            surface,
            landmarks,
            options,
            imlop,
            true_cam_from_ct,
        ).table
        for model in ["fused_global", "fused_depth_scaling"]:
            values = table[table["model"] == model].set_index("metric")["value"]
            rows.append(
                [
                    f"{label} ({model[6:]})",
                    *values[SCORES],
                    *values[["true_" + s for s in SCORES]],
                    values["tre_mm"],
                ]
            )

    sfm_to_mm = true_alignment(video.cam_from_world, true_cam_from_ct).scale
    median_mm = sfm_to_mm * float(np.median(video.observations["depth"]))
    sparse = [video.sparse_depth(j) > 0 for j in range(len(video))]
    ratios = [t[s] / p[s] for t, p, s in zip(true_depth, predictions["depth"], sparse, strict=True)]
    predicted_mm = np.median(np.concatenate(ratios)) * predictions["depth"]

    def at_true_poses(depth: np.ndarray, fusion: FusionOptions) -> list[float]:
        grid = fusion_grid(median_mm, fusion)
        viewed = viewed_points(
            make_scene(surface.vertices, surface.triangles),
            video.K,
            video.mask,
            true_cam_from_ct,
            grid.max_depth,
            fusion.viewed_spacing_mm,
        )
        mesh = fuse(
            args.video,
            depth,
            video.images,
            video.mask,
            video.K,
            true_cam_from_ct,
            grid,
            fusion.min_weight,
        )
        vertices, triangles = mesh_arrays(mesh)
        distance = surface.distance(vertices)
        covered = completeness(viewed, vertices, triangles, fusion.completeness_mm)
        return [distance.mean(), np.percentile(distance, 95), covered]

    if args.sweep:
        print(
            "max_depth_ratio truncation_voxels: accuracy mean, p95 mm, completeness "
            "(prediction fused with the true poses)"
        )
        for ratio in [1.5, 2.0, 3.0]:
            for truncation in [4.0, 8.0]:
                fusion = replace(options, max_depth_ratio=ratio, truncation_voxels=truncation)
                score = at_true_poses(predicted_mm, fusion)
                print(ratio, truncation, " ".join(f"{v:.3f}" for v in score), flush=True)
        return
    prediction = PredictionOptions.from_config(config["evaluation"]["prediction"])
    evaluated("predicted + sfm", predictions["depth"], predictions["scale"])
    truth32 = true_depth.astype(np.float32)
    evaluated("true depth + sfm", truth32, sfm_scales(truth32, video, prediction))
    for label, depth in [
        ("predicted + true poses", predicted_mm),
        ("true depth + true poses", true_depth),
    ]:
        score = at_true_poses(depth, options)
        rows.append([label, *score, *score, 0.0])
    columns = ["variant", *SCORES, *["true_" + s for s in SCORES], "tre_mm"]
    pd.set_option("display.width", 200)
    print(pd.DataFrame(rows, columns=columns).round(3).to_string(index=False))
    scale = predictions["scale"]
    print(
        f"per-frame Depth Scaling scale: std / mean {np.std(scale) / np.mean(scale):.3f}, "
        f"max / min {scale.max() / scale.min():.3f}"
    )


if __name__ == "__main__":
    main()
