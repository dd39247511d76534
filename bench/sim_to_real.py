"""Sim-to-real: a model trained on the synthetic data, on real in-vivo sinus frames.

Predicts the depth of every frame of ``../shared/data/real_sinus_dev/`` (35 frames, 1920x1080,
already undistorted; read its SOURCE.txt) with :func:`endodepth.inference.predict_depth` and
scores it against the authors' own SfM points (``structure.ply``) projected into each frame
that sees them (``view_indexes_per_point``) with their poses (``motion.yaml``, camera-to-world)
and intrinsics, at the points that land inside the image and the mask with ``z > 0``. Each frame
is median-scaled (``median(z_sfm) / median(z_pred)`` over its points), then abs rel and
delta < 1.25 are computed; beside it, the same scores of a constant depth (any constant gives
the same scores after median scaling). Prints one line per frame and the means over frames::

    python bench/sim_to_real.py --model results/fold_patient4/model.pt \
        --data ../shared/data/real_sinus_dev --out benchmarks/sim_to_real.tsv

``--frames N`` scores the first N frames only; ``--height`` and ``--width`` are the network
grid (default: the ``sparse_data`` defaults; the model's training resolution is the natural one).

The authors' SfM is a reference, not ground truth (SOURCE.txt).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import yaml

from endodepth.camera import Camera
from endodepth.evaluation.metrics import abs_rel, delta, median_scale
from endodepth.geometry import invert, make_pose, matrix_from_quaternion, project, transform
from endodepth.inference import predict_depth
from endodepth.learning.model import load_model
from endodepth.training_data.sparse_data import SparseDataOptions


def read_authors_sfm(folder: Path) -> dict:
    """The authors' SfM of one sequence: ``frames (N,)``, ``cam_from_world (N, 4, 4)``,
    ``points (P, 3)``, ``seen_by`` (a list of P frame-number arrays) and the camera."""
    frames = np.loadtxt(folder / "visible_view_indexes", dtype=np.int64)
    motion = yaml.safe_load((folder / "motion.yaml").read_text())["poses[]"]
    poses = []
    for j in range(len(frames)):
        pose = motion[f"poses[{j}]"]
        q = pose["orientation"]
        rotation = matrix_from_quaternion(np.array([q["w"], q["x"], q["y"], q["z"]]))
        position = np.array([pose["position"][axis] for axis in "xyz"])
        poses.append(invert(make_pose(rotation, position)))
    lines = (folder / "structure.ply").read_text().splitlines()
    count = int(next(line for line in lines if line.startswith("element vertex")).split()[-1])
    start = lines.index("end_header") + 1
    points = np.array([[float(x) for x in line.split()[:3]] for line in lines[start:][:count]])
    seen_by, current = [], None
    for value in np.loadtxt(folder / "view_indexes_per_point", dtype=np.int64):
        if value < 0:
            current = []
            seen_by.append(current)
        else:
            current.append(value)
    fx, fy, cx, cy = np.loadtxt(folder / "camera_intrinsics_per_view")[:4]
    image = cv2.imread(str(folder / f"{frames[0]:08d}.jpg"))
    camera = Camera(image.shape[1], image.shape[0], fx, fy, cx, cy)
    if len(seen_by) != len(points):
        raise ValueError(f"{folder}: {len(points)} points but {len(seen_by)} view lists")
    return {
        "frames": frames,
        "cam_from_world": np.stack(poses),
        "points": points,
        "seen_by": [np.array(s) for s in seen_by],
        "camera": camera,
    }


def frame_points(sfm: dict, j: int, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(M, 2)`` int and SfM depths ``(M,)`` of the points frame ``j`` sees, inside the
    image and ``mask`` with ``z > 0``."""
    seen = np.array([sfm["frames"][j] in s for s in sfm["seen_by"]])
    uv, z = project(transform(sfm["cam_from_world"][j], sfm["points"][seen]), sfm["camera"].K)
    pixel = np.rint(uv).astype(np.int64)
    height, width = mask.shape
    inside = (z > 0) & (pixel[:, 0] >= 0) & (pixel[:, 0] < width)
    inside &= (pixel[:, 1] >= 0) & (pixel[:, 1] < height)
    inside[inside] &= mask[pixel[inside, 1], pixel[inside, 0]]
    return pixel[inside], z[inside]


def scores(pred: np.ndarray, sfm_depth: np.ndarray) -> dict[str, float]:
    scaled = median_scale(pred, sfm_depth) * pred
    return {"abs_rel": abs_rel(scaled, sfm_depth), "delta_1.25": delta(scaled, sfm_depth, 1.25)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("results/fold_patient4/model.pt"))
    parser.add_argument("--data", type=Path, default=Path("../shared/data/real_sinus_dev"))
    parser.add_argument("--height", type=int, default=SparseDataOptions.height)
    parser.add_argument("--width", type=int, default=SparseDataOptions.width)
    parser.add_argument("--out", type=Path, default=None, help="per-frame TSV")
    parser.add_argument("--frames", type=int, default=0, help="first frames only (0: all)")
    args = parser.parse_args()
    model = load_model(args.model)
    sfm = read_authors_sfm(args.data)
    mask = cv2.imread(str(args.data / "undistorted_mask.bmp"), cv2.IMREAD_GRAYSCALE) > 127
    rows = []
    frames = sfm["frames"][: args.frames] if args.frames else sfm["frames"]
    for j, frame in enumerate(frames):
        bgr = cv2.imread(str(args.data / f"{frame:08d}.jpg"))
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        depth, _ = predict_depth(
            model, image, sfm["camera"], mask, height=args.height, width=args.width
        )
        pixel, z = frame_points(sfm, j, mask)
        pred = depth[pixel[:, 1], pixel[:, 0]]
        keep = np.isfinite(pred) & (pred > 0)
        network = scores(pred[keep], z[keep])
        constant = scores(np.ones(keep.sum()), z[keep])
        rows.append(
            {"frame": int(frame), "points": int(keep.sum())}
            | {f"model_{k}": v for k, v in network.items()}
            | {f"constant_{k}": v for k, v in constant.items()}
        )
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format="%.3f"))
    means = table.drop(columns="frame").mean()
    listed = sum(len(seen) for seen in sfm["seen_by"])
    used = int(table["points"].sum())
    print(f"\nmean over {len(table)} frames; {used} of the {listed} point observations listed")
    print("project inside the image and the mask with z > 0 and are scored:")
    print(means.to_string(float_format="%.3f"))
    better = int((table["model_abs_rel"] < table["constant_abs_rel"]).sum())
    print(f"the model's abs rel is below the constant's in {better} of {len(table)} frames")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, sep="\t", index=False)


if __name__ == "__main__":
    main()
