"""SfM settings on the synthetic development videos against their truth.

Runs the features and SfM of the workflow (:func:`endodepth.training_data.sfm.reconstruct_frames`,
with the config's ``sfm`` section, each video's camera-sheet SfM options and ``--set`` on top)
on the undistorted frames of finished videos (``<results>/videos/<video>/undistorted``) and
prints one JSON row per video: frames registered in the chosen piece and kept after the checks,
camera path error after a similarity fit against the truth (% of the true path length), median
relative depth error of the SfM points at their keypoints after one global scale (%), points,
frames the checks took out, and the seconds of extraction, matching and mapping. By default the
videos are the development videos of the config's sheet (``role: development`` and the
validation subjects); a test patient's video is refused unless ``--final-evaluation`` is given
(docs/protocol.md).

    python bench/sfm_synthetic.py [--videos cadaver1 dev3] [--set mapper=incremental ...]
    python bench/sfm_synthetic.py --root .test --videos c1   # a run of snakemake --directory .test

``--root`` is the workflow's working directory (default: the repository root), with
``config/config.yaml`` and ``results/`` in it unless ``--config`` or ``--results`` say otherwise.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import yaml
from fold import (
    add_final_evaluation_option,
    add_root_option,
    add_set_option,
    development_only,
    read_config_sheet,
    sfm_overrides,
    video_sheet,
)
from training_data_quality import depth_error, trajectory_error

from endodepth.synthetic.truth import read_truth
from endodepth.training_data.point_filter import PointFilterOptions, filter_points
from endodepth.training_data.sfm import SfmOptions, camera_section, read_model, reconstruct_frames
from endodepth.training_data.undistortion import read_undistorted


def measure_video(
    results: Path, video: str, camera: str, options: SfmOptions, threads: int
) -> dict:
    """One video's SfM with ``options``, scored against its truth."""
    folder = read_undistorted(results / "videos" / video / "undistorted")
    truth = read_truth(results / "synthetic" / video / "truth")
    with tempfile.TemporaryDirectory(prefix="sfm-synthetic-") as work:
        start = time.perf_counter()
        quality = reconstruct_frames(
            folder.images,
            folder.image_names(),
            folder.mask_path,
            folder.camera().K,
            Path(work) / "sfm",
            options,
            threads=threads,
            source=video,
        )
        seconds = time.perf_counter() - start
        model = read_model(Path(work) / "sfm")
    chosen = quality[quality["chosen"]].iloc[0]
    first = model.segment == 0
    segment_0 = type(model)(
        frame_index=model.frame_index[first],
        image_names=[n for n, f in zip(model.image_names, first, strict=True) if f],
        cam_from_world=model.cam_from_world[first],
        K=model.K,
        width=model.width,
        height=model.height,
        points=model.points[model.points["segment"] == 0],
        observations=model.observations[first[model.observations["frame_pos"].to_numpy()]],
    )
    points = filter_points(segment_0, PointFilterOptions())
    calibration = results / "cameras" / camera / "calibration.json"
    return {
        "video": video,
        "frames": int(chosen["frames"]),
        "registered": int(chosen["registered"]),
        "segment_frames": len(model.frame_index),
        "dropped_frames": int(chosen["dropped_frames"]),
        "attempts": int(quality["attempt"].nunique()),
        "path_error_percent": round(trajectory_error(segment_0, truth), 3),
        "depth_error_percent": round(depth_error(segment_0, points, truth, calibration), 2),
        "points": int(chosen["points"]),
        "filtered_points": int(points["inlier"].sum()),
        "problems": chosen["problems"],
        "extraction_s": round(float(chosen["extraction_s"]), 1),
        "matching_s": round(float(chosen["matching_s"]), 1),
        "mapping_s": round(float(chosen["sfm_s"]), 1),
        "sfm_s": round(seconds, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_root_option(parser)
    parser.add_argument("--config", type=Path, help="default: ROOT/config/config.yaml")
    parser.add_argument("--results", type=Path, help="default: ROOT/results")
    parser.add_argument("--videos", nargs="+", help="default: the sheet's development videos")
    parser.add_argument("--threads", type=int, default=2)
    add_set_option(parser)
    add_final_evaluation_option(parser)
    arguments = parser.parse_args()
    root = arguments.root
    config_path = arguments.config or root / "config" / "config.yaml"
    config = yaml.safe_load(config_path.read_text())
    results = arguments.results or root / "results"
    sheet = video_sheet(config, root)
    cameras = read_config_sheet(config, "cameras", root)
    development = sheet[
        (sheet["role"] == "development") | sheet["patient"].isin(config["folds"]["validation"])
    ]
    videos = arguments.videos or [v for v in development.index if sheet.loc[v, "truth"]]
    patients = sorted(set(sheet.loc[videos, "patient"]))
    development_only(config, patients, arguments.final_evaluation, root)
    overrides = sfm_overrides(arguments.set)
    for video in videos:
        camera = sheet.loc[video, "camera"]
        section = camera_section(config["sfm"], cameras.loc[camera]) | overrides
        row = measure_video(
            results, video, camera, SfmOptions.from_config(section), arguments.threads
        )
        print(json.dumps({**overrides, **row}), flush=True)


if __name__ == "__main__":
    main()
