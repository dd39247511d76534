"""Training-data quality of each video against the synthetic ground truth (docs/training-data.md).

For every video of the sheet with a ``truth`` folder, compares the outputs of the stages
calibrate .. sparse_data with the truth and prints one row per video:

- calibration: focal length error (%), principal point error (px), RMS (px);
- SfM: registered fraction; camera-centre RMSE after a similarity (Umeyama) fit, as % of the
  true path length; median relative depth error of the SfM points at their keypoints after one
  global scale; share of the filtered points' own observations that reproject (stored poses)
  inside the field-of-view mask;
- sparse data: median error (px, training resolution) of the sparse flow F^s_{j,k} against the
  flow from true depth and true poses at the same pixels, over frame pairs 5..30 apart (the
  paper's frame interval), at the points the Sparse Flow Loss uses; also weighted by the soft
  mask, as the loss weights them;
- speed: seconds of each stage from ``benchmarks/<rule>/<video>.tsv`` and the share of all
  stages but SfM (calibration counted once per camera) in the SfM time (the rules
  ``sfm_features``, ``sfm_matches`` and ``sfm`` together, ``sfm_total_s``).

Run from the workflow's working directory after the stages ran::

    python bench/training_data_quality.py --sheet config/videos.tsv --out \
        benchmarks/training_data_quality.tsv

Only the development videos (``role: development`` and the validation subjects, docs/protocol.md)
are scored unless ``--final-evaluation`` is given (a final check of every video's training
data, which chooses nothing).

Truth is read here only, never by a stage.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from fold import add_final_evaluation_option
from scipy.ndimage import map_coordinates

from endodepth.camera import Camera, project_points, undistortion_maps
from endodepth.evaluation.sfm_reference import path_error_percent
from endodepth.folds import development_patients
from endodepth.geometry import invert, project, transform
from endodepth.synthetic.truth import read_truth
from endodepth.training_data.calibration import load_calibration
from endodepth.training_data.sfm import read_model
from endodepth.training_data.sparse_video import load_sparse_video
from endodepth.training_data.undistortion import read_undistorted, undistorted_camera

STAGES = ["undistort", "filter_points", "smooth_visibility", "sparse_data"]
SFM_RULES = ["sfm_features", "sfm_matches", "sfm"]


def calibration_errors(calibration_path: Path, camera: Camera) -> dict:
    calibration = load_calibration(calibration_path)
    K = calibration.camera.K
    return {
        "focal_error_percent": 100
        * max(abs(K[0, 0] / camera.fx - 1), abs(K[1, 1] / camera.fy - 1)),
        "principal_point_error_px": float(np.hypot(K[0, 2] - camera.cx, K[1, 2] - camera.cy)),
        "calibration_rms_px": calibration.rms_px,
    }


def trajectory_error(model, truth) -> float:
    """Camera-centre RMSE after a similarity fit, % of the true path length."""
    true_poses = truth.cam_from_world[np.searchsorted(truth.frames, model.frame_index)]
    return path_error_percent(invert(model.cam_from_world)[:, :3, 3], invert(true_poses)[:, :3, 3])


def sample(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image: (H, W)`` at float pixels (OpenCV convention); 0 outside."""
    return map_coordinates(image.astype(np.float64), [v, u], order=1, mode="constant")


def sample_depth(depth: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear z-depth of ``depth: (H, W)``, 0 where any of the four neighbours has none."""
    valid = sample((depth > 0).astype(np.float64), u, v) > 1 - 1e-9
    return np.where(valid, sample(depth, u, v), 0.0)


def depth_error(model, points: pd.DataFrame, truth, calibration_path: Path) -> float:
    """Median relative error of the filtered points' depths after one global scale (%)."""
    raw = load_calibration(calibration_path).camera
    maps = undistortion_maps(raw, undistorted_camera(raw))
    inliers = points.loc[points["inlier"], "point"]
    obs = model.observations[model.observations["point"].isin(inliers)]
    xyz = model.points.set_index("point").loc[obs["point"], ["x", "y", "z"]].to_numpy()
    frame_pos = obs["frame_pos"].to_numpy()
    depth = np.einsum("nij,nj->ni", model.cam_from_world[frame_pos, :3, :3], xyz)[:, 2]
    depth += model.cam_from_world[frame_pos, 2, 3]
    raw_u = sample(maps[0], obs["u"].to_numpy(), obs["v"].to_numpy())
    raw_v = sample(maps[1], obs["u"].to_numpy(), obs["v"].to_numpy())
    truth_row = np.searchsorted(truth.frames, model.frame_index[frame_pos])
    true_depth = np.zeros(len(obs))
    for row in np.unique(truth_row):
        at = truth_row == row
        true_depth[at] = sample_depth(truth.depth[row], raw_u[at], raw_v[at])
    valid = true_depth > 0
    scale = np.median(true_depth[valid] / depth[valid])
    return float(
        100 * np.median(np.abs(scale * depth[valid] - true_depth[valid]) / true_depth[valid])
    )


def reprojection_inside_mask(model, points: pd.DataFrame, mask: np.ndarray) -> float:
    """Share (%) of the filtered points' SfM observations reprojecting inside the mask."""
    inliers = points.loc[points["inlier"], "point"]
    obs = model.observations[model.observations["point"].isin(inliers)]
    xyz = model.points.set_index("point").loc[obs["point"], ["x", "y", "z"]].to_numpy()
    frame_pos = obs["frame_pos"].to_numpy()
    cam = np.einsum("nij,nj->ni", model.cam_from_world[frame_pos, :3, :3], xyz)
    cam += model.cam_from_world[frame_pos, :3, 3]
    uv, z = project(cam, model.K)
    pixel = np.rint(uv).astype(int)
    inside = (z > 0) & (pixel[:, 0] >= 0) & (pixel[:, 0] < mask.shape[1])
    inside &= (pixel[:, 1] >= 0) & (pixel[:, 1] < mask.shape[0])
    inside[inside] = mask[pixel[inside, 1], pixel[inside, 0]]
    return float(100 * inside.mean())


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value below which half of the total weight lies."""
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, cumulative[-1] / 2)])


def flow_errors(sparse, truth, pairs: int = 60, seed: int = 0) -> dict:
    """Median |F^s_{j,k} - F^true_{j,k}| (training pixels) over random pairs 5..30 apart.

    At each pixel of frame j where the Sparse Flow Loss looks (``SparseVideo.sparse_flow_mask``:
    a point in front of camera k), the true flow moves the true surface point of that pixel (true
    depth, true poses). Also weighted by the soft mask M_j, as the loss weights it (eq. 10), and
    per range of frame distances.
    """
    rng = np.random.default_rng(seed)
    K_inverse = np.linalg.inv(sparse.K)
    errors, gaps, weights = [], [], []
    for _ in range(pairs):
        gap = int(rng.integers(5, 31))
        j = int(rng.integers(0, len(sparse) - gap))
        k = j + gap
        weight = sparse.sparse_flow_mask(j, k)
        obs = sparse.observations[sparse.observations["frame_pos"] == j]
        pixel_u, pixel_v = np.rint(obs["u"]).astype(int), np.rint(obs["v"]).astype(int)
        nearest = (
            obs.assign(pixel=pixel_v * sparse.width + pixel_u)
            .sort_values("depth")
            .drop_duplicates("pixel")
            .index
        )
        obs = obs.loc[nearest]
        pixel_u, pixel_v = np.rint(obs["u"]).astype(int), np.rint(obs["v"]).astype(int)
        flow = sparse.sparse_flow(j, k)[:, pixel_v, pixel_u].T * [sparse.width, sparse.height]
        uv_j = obs[["u", "v"]].to_numpy()
        rays = np.c_[uv_j, np.ones(len(uv_j))] @ K_inverse.T
        raw, _ = project_points(rays, truth.camera)
        row_j, row_k = np.searchsorted(truth.frames, sparse.frame_index[[j, k]])
        true_z = sample_depth(truth.depth[row_j], raw[:, 0], raw[:, 1])
        valid = (true_z > 0) & (weight[pixel_v, pixel_u] > 0)
        T_k_from_j = truth.cam_from_world[row_k] @ invert(truth.cam_from_world[row_j])
        uv_k, _ = project(transform(T_k_from_j, rays[valid] * true_z[valid, None]), sparse.K)
        errors.append(np.linalg.norm(flow[valid] - (uv_k - uv_j[valid]), axis=1))
        gaps.append(np.full(valid.sum(), gap))
        weights.append(weight[pixel_v[valid], pixel_u[valid]])
    error, gap, weight = np.concatenate(errors), np.concatenate(gaps), np.concatenate(weights)
    result = {
        "flow_median_error_px": float(np.median(error)),
        "flow_weighted_median_error_px": weighted_median(error, weight),
    }
    for low, high in [(5, 10), (11, 20), (21, 30)]:
        inside = (gap >= low) & (gap <= high)
        result[f"flow_median_error_px_gap{low}_{high}"] = float(np.median(error[inside]))
    return result


def stage_seconds(root: Path, rule: str, name: str) -> float:
    path = root / "benchmarks" / rule / f"{name}.tsv"
    return float(pd.read_csv(path, sep="\t")["s"].iloc[-1]) if path.is_file() else float("nan")


def evaluate_video(root: Path, row: pd.Series, cameras_per_video: float) -> dict:
    truth = read_truth(row["truth"])
    video = root / "results/videos" / row["video"]
    calibration_path = root / "results/cameras" / row["camera"] / "calibration.json"
    model = read_model(video / "sfm")
    points = pd.read_parquet(video / "points.parquet")
    sparse = load_sparse_video(video / "sparse")
    quality = pd.read_csv(video / "sfm_quality.tsv", sep="\t")
    chosen = quality[quality["chosen"]].iloc[0]
    seconds = {rule: stage_seconds(root, rule, row["video"]) for rule in [*SFM_RULES, *STAGES]}
    seconds["calibrate"] = stage_seconds(root, "calibrate", row["camera"]) * cameras_per_video
    others = sum(seconds[rule] for rule in [*STAGES, "calibrate"])
    seconds["sfm_total"] = sum(seconds[rule] for rule in SFM_RULES)
    return {
        "video": row["video"],
        **calibration_errors(calibration_path, truth.camera),
        "registered_fraction": float(chosen["registered_fraction"]),
        "sfm_attempts": quality["attempt"].nunique(),
        "sfm_points": int(chosen["points"]),
        "mean_reprojection_error_px": float(chosen["mean_reprojection_error_px"]),
        "trajectory_error_percent_of_path": trajectory_error(model, truth),
        "depth_median_relative_error_percent": depth_error(model, points, truth, calibration_path),
        "reprojected_inside_mask_percent": reprojection_inside_mask(
            model, points, read_undistorted(video / "undistorted").mask()
        ),
        **flow_errors(sparse, truth),
        **{f"{rule}_s": value for rule, value in seconds.items()},
        "others_share_of_sfm_percent": 100 * others / seconds["sfm_total"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("."), help="workflow working directory")
    parser.add_argument("--sheet", type=Path, default=Path("config/videos.tsv"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/training_data_quality.tsv"))
    parser.add_argument("--validation", nargs="*", default=["cadaver1"], help="validation subjects")
    add_final_evaluation_option(parser)
    arguments = parser.parse_args()
    sheet = pd.read_csv(
        arguments.root / arguments.sheet, sep="\t", dtype=str, keep_default_na=False
    )
    sheet = sheet[sheet.get("truth", "") != ""]
    if not arguments.final_evaluation:  # development videos only (docs/protocol.md)
        sheet = sheet[sheet["patient"].isin(development_patients(sheet, arguments.validation))]
    per_camera = sheet.groupby("camera")["video"].transform("count")
    rows = []
    for (_, row), count in zip(sheet.iterrows(), per_camera, strict=True):
        if not (arguments.root / "results/videos" / row["video"] / "sparse").is_dir():
            print(f"skipping {row['video']}: no sparse data yet")
            continue
        row = row.copy()
        row["truth"] = str(arguments.root / row["truth"])
        rows.append(evaluate_video(arguments.root, row, 1.0 / count))
    table = pd.DataFrame(rows)
    arguments.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(arguments.out, sep="\t", index=False, float_format="%.4g")
    with pd.option_context("display.width", 200, "display.max_columns", 50):
        print(table.set_index("video").T.to_string(float_format=lambda x: f"{x:.4g}"))
    print(json.dumps({"summary": summarise(table)}, indent=1))


def summarise(table: pd.DataFrame) -> dict:
    """Worst value of each target over the videos, and whether every target holds."""
    worst = {
        "focal_error_percent": table["focal_error_percent"].max(),
        "principal_point_error_px": table["principal_point_error_px"].max(),
        "calibration_rms_px": table["calibration_rms_px"].max(),
        "registered_fraction": table["registered_fraction"].min(),
        "trajectory_error_percent_of_path": table["trajectory_error_percent_of_path"].max(),
        "depth_median_relative_error_percent": table["depth_median_relative_error_percent"].max(),
        "reprojected_inside_mask_percent": table["reprojected_inside_mask_percent"].min(),
        "flow_median_error_px": table["flow_median_error_px"].max(),
        "flow_weighted_median_error_px": table["flow_weighted_median_error_px"].max(),
        "others_share_of_sfm_percent": table["others_share_of_sfm_percent"].max(),
    }
    targets = {
        "focal_error_percent": worst["focal_error_percent"] <= 0.5,
        "principal_point_error_px": worst["principal_point_error_px"] <= 1.0,
        "calibration_rms_px": worst["calibration_rms_px"] < 0.5,
        "registered_fraction": worst["registered_fraction"] >= 0.95,
        "trajectory_error_percent_of_path": worst["trajectory_error_percent_of_path"] <= 1.0,
        "depth_median_relative_error_percent": worst["depth_median_relative_error_percent"] <= 2.0,
        "reprojected_inside_mask_percent": worst["reprojected_inside_mask_percent"] == 100.0,
        "flow_median_error_px": worst["flow_median_error_px"] < 0.5,
        "flow_weighted_median_error_px": worst["flow_weighted_median_error_px"] < 0.5,
        "others_share_of_sfm_percent": worst["others_share_of_sfm_percent"] < 15.0,
    }
    return {
        name: {"worst": float(value), "met": bool(targets[name])} for name, value in worst.items()
    }


if __name__ == "__main__":
    main()
