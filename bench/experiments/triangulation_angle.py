"""The triangulation-angle filter, measured on the data the tuning protocol allows.

docs/evaluation.md's protocol: settings are chosen on the validation subject (cadaver1) or the
real development frames, never on a reported fold. For a synthetic video with truth (a
workflow run's SfM and undistorted frames), rebuilds the points, visibility and sparse data as
the stages do, once per minimum angle, and prints one JSON row per minimum: the angle, the
parallax it means in pixels (``f * angle``, f the camera's focal length in frame pixels), the
share of points kept, the median relative depth error of the kept points after one global
scale, and the sparse-flow error at the kept points (pairs 5..30 apart; the functions of
``bench/training_data_quality.py``). With ``--real`` it reconstructs the 35 real sinus frames
instead (default SfM options) and prints the points kept per minimum.

    python bench/experiments/triangulation_angle.py --root . --video cadaver1 --angles 0 1 2 3 4 5 6 8
    python bench/experiments/triangulation_angle.py --real --angles 0 0.5 1 1.25 1.5 2 3 5
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from endodepth.evaluation.sfm_reference import read_reference
from endodepth.synthetic.truth import read_truth
from endodepth.training_data.point_filter import PointFilterOptions, filter_points
from endodepth.training_data.sfm import SfmOptions, read_model, reconstruct_frames
from endodepth.training_data.sparse_data import SparseDataOptions, build_sparse_video
from endodepth.training_data.undistortion import read_undistorted
from endodepth.training_data.visibility import VisibilityOptions, smooth_segment_visibility

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/, for its modules (README.md)
from training_data_quality import depth_error, flow_errors  # noqa: E402

REAL = Path(__file__).resolve().parents[2] / "../shared/data/real_sinus_dev"


def points_at(model, angle: float) -> pd.DataFrame:
    """The points table of the default filters with the minimum angle ``angle`` (degrees) on
    this model's camera."""
    parallax = model.K[0, 0] * np.radians(angle)
    return filter_points(model, PointFilterOptions(min_triangulation_parallax_px=parallax))


def synthetic_rows(root: Path, video: str, angles: list[float]) -> list[dict]:
    config = yaml.safe_load((root / "config/config.yaml").read_text())
    sheet = pd.read_csv(root / config["videos"], sep="\t", dtype=str).set_index("video")
    folder = root / "results/videos" / video
    model = read_model(folder / "sfm")
    undistorted = read_undistorted(folder / "undistorted")
    truth = read_truth(root / sheet.loc[video, "truth"])
    calibration = root / "results/cameras" / sheet.loc[video, "camera"] / "calibration.json"
    options = SparseDataOptions.from_config(config["sparse_data"])
    rows = []
    for angle in angles:
        points = points_at(model, angle)
        inliers = points.loc[points["inlier"], "point"]
        observed = model.observations[model.observations["point"].isin(inliers)]
        visibility = smooth_segment_visibility(
            observed, model.segment, VisibilityOptions.from_config(config["visibility"])
        )
        sparse = build_sparse_video(
            read_image=lambda j: undistorted.read_image(model.image_names[j]),
            fov_mask=undistorted.mask(),
            K=model.K,
            frame_index=model.frame_index,
            cam_from_world=model.cam_from_world,
            points=points[points["inlier"]],
            visibility=visibility,
            options=options,
            divisor=2 ** len(config["model"]["down_layers"]),
            segment=model.segment,
        )
        rows.append(
            {"video": video, **angle_figures(model, points, angle)}
            | {"depth_median_error_percent": depth_error(model, points, truth, calibration)}
            | flow_errors(sparse, truth)
        )
    return rows


def angle_figures(model, points: pd.DataFrame, angle: float) -> dict:
    return {
        "min_angle_deg": angle,
        "parallax_px": float(model.K[0, 0] * np.radians(angle)),
        "points": len(points),
        "kept": int(points["inlier"].sum()),
        "kept_percent": float(100 * points["inlier"].mean()),
    }


def real_rows(angles: list[float], threads: int) -> list[dict]:
    reference = read_reference(REAL)
    with tempfile.TemporaryDirectory(prefix="angle-real-") as work:
        reconstruct_frames(
            reference.folder,
            reference.image_names,
            reference.mask_path,
            reference.K,
            Path(work) / "sfm",
            SfmOptions(),
            threads=threads,
        )
        model = read_model(Path(work) / "sfm")
    return [
        {"video": "real_sinus_dev", **angle_figures(model, points_at(model, a), a)} for a in angles
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("."), help="workflow working directory")
    parser.add_argument("--video", default="cadaver1")
    parser.add_argument("--real", action="store_true", help="the 35 real frames instead")
    parser.add_argument("--angles", type=float, nargs="+", default=[0, 1, 2, 3, 4, 5, 6, 8])
    parser.add_argument("--threads", type=int, default=1)
    arguments = parser.parse_args()
    if arguments.real:
        rows = real_rows(arguments.angles, arguments.threads)
    else:
        rows = synthetic_rows(arguments.root, arguments.video, arguments.angles)
    for row in rows:
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))


if __name__ == "__main__":
    main()
