"""COLMAP SfM through pycolmap on a rendered video: fixed camera, pose convention, trajectory."""

import contextlib
import sqlite3

import cv2
import numpy as np
import pandas as pd
import pycolmap
import pytest
from PIL import Image
from test_undistortion import LENS
from training_data_scene import CAMERA, render_terrain

from endodepth.camera import fov_mask
from endodepth.evaluation.sfm_reference import path_error_percent as sfm_path_error
from endodepth.geometry import invert, project, transform, umeyama
from endodepth.synthetic.dataset import SyntheticOptions, synthesize_subject
from endodepth.synthetic.truth import read_truth
from endodepth.training_data.sfm import (
    SfmError,
    SfmModel,
    SfmOptions,
    _extract,
    _match,
    check_chosen,
    colmap_camera_params,
    feature_scale,
    match_features,
    normalise_contrast,
    preference,
    quality_problems,
    read_model,
    reconstruct_frames,
    segment_rows,
)
from endodepth.training_data.sfm_checks import check_frames, piece
from endodepth.training_data.sfm_figure import sfm_figure
from endodepth.training_data.undistortion import read_undistorted, write_undistorted
from endodepth.video import read_frames

FRAMES = 24


@pytest.fixture(scope="module")
def reconstruction(tmp_path_factory):
    root = tmp_path_factory.mktemp("sfm")
    video = render_terrain(FRAMES, seed=7)
    write_undistorted(root / "undistorted", enumerate(video.frames), LENS, fov_mask(CAMERA), 3)
    folder = read_undistorted(root / "undistorted")
    quality = reconstruct_folder(folder, root / "sfm", SfmOptions(), threads=2)
    return read_model(root / "sfm"), quality, video, folder


def reconstruct_folder(folder, output, options: SfmOptions, threads: int = 1) -> pd.DataFrame:
    """Features and SfM of every frame of an undistorted folder with its camera and mask."""
    return reconstruct_frames(
        folder.images,
        folder.image_names(),
        folder.mask_path,
        folder.camera().K,
        output,
        options,
        threads=threads,
    )


def test_colmap_pixel_centres_are_shifted_by_half_a_pixel():
    assert colmap_camera_params(CAMERA.K) == [150.0, 151.0, 121.8, 99.1]


def test_every_frame_registered_with_the_fixed_camera(reconstruction):
    model, quality, _, _ = reconstruction
    assert len(model.frame_index) == FRAMES
    np.testing.assert_array_equal(model.frame_index, np.arange(FRAMES))
    np.testing.assert_allclose(model.K, CAMERA.K, atol=1e-9)
    chosen = quality[quality["chosen"]].iloc[0]
    assert chosen["registered"] == FRAMES and chosen["problems"] == ""
    assert set(quality.columns) >= {"points", "mean_track_length", "mean_reprojection_error_px"}


def test_pose_convention_by_reprojection(reconstruction):
    """Points projected with cam_from_world land on their keypoints, inside the mask."""
    model, _, _, folder = reconstruction
    xyz = model.points.set_index("point").loc[model.observations["point"], ["x", "y", "z"]]
    frame_pos = model.observations["frame_pos"].to_numpy()
    uv = np.empty((len(frame_pos), 2))
    uv_inverted = np.empty_like(uv)
    for j in np.unique(frame_pos):
        rows = frame_pos == j
        points = xyz.to_numpy()[rows]
        uv[rows] = project(transform(model.cam_from_world[j], points), model.K)[0]
        uv_inverted[rows] = project(transform(invert(model.cam_from_world[j]), points), model.K)[0]
    keypoints = model.observations[["u", "v"]].to_numpy()
    error = np.linalg.norm(uv - keypoints, axis=1)
    assert np.median(error) < 0.5
    mask = folder.mask()
    pixel = np.rint(uv).astype(int)
    assert mask[pixel[:, 1], pixel[:, 0]].mean() == 1.0
    assert np.median(np.linalg.norm(uv_inverted - keypoints, axis=1)) > 10.0


def path_error_percent(model, video) -> float:
    """Camera-centre RMSE of ``model`` after a similarity fit to the true path, % of its length."""
    true_centres = invert(video.cam_from_world[model.frame_index])[:, :3, 3]
    centres = invert(model.cam_from_world)[:, :3, 3]
    scale, rotation, translation = umeyama(centres, true_centres)
    error = np.linalg.norm(centres @ rotation.T * scale + translation - true_centres, axis=1)
    path = np.linalg.norm(np.diff(true_centres, axis=0), axis=1).sum()
    return 100 * np.sqrt(np.mean(error**2)) / path


def test_trajectory_matches_the_truth_after_a_similarity(reconstruction):
    model, _, video, _ = reconstruction
    assert path_error_percent(model, video) < 1.0


def test_observation_table_is_tidy(reconstruction):
    model, _, _, _ = reconstruction
    assert not model.observations.duplicated(["frame_pos", "point"]).any()
    counts = model.observations.groupby("point").size()
    track = model.points.set_index("point")["track_length"]
    pd.testing.assert_series_equal(counts.sort_index(), track.sort_index(), check_names=False)


def test_quality_checks_name_each_problem(reconstruction):
    _, quality, _, _ = reconstruction
    assert quality.loc[quality["chosen"], "max_step_ratio"].item() < 3.0
    good = {
        "frames": 100,
        "registered": 100,
        "registered_fraction": 1.0,
        "points": 5000,
        "mean_track_length": 9.0,
        "mean_reprojection_error_px": 1.5,
        "feature_scale": 2.0,
        "mean_reprojection_error_feature_px": 0.75,
        "max_step_ratio": 1.5,
    }
    assert quality_problems(good, SfmOptions()) == []
    bad = good | {"registered": 90, "registered_fraction": 0.9, "max_step_ratio": 80.0}
    bad |= {"mean_reprojection_error_feature_px": 1.6, "mean_track_length": 3.0}
    problems = quality_problems(bad, SfmOptions())
    assert len(problems) == 3  # a camera jump is the frame checks' to cut, not a model problem
    assert problems[0].startswith("registered 90/100 frames")
    assert problems[-1].startswith("mean track length 3.00")


def test_unmatchable_video_fails_with_the_cause(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (200, 240, 3), dtype=np.uint8) for _ in range(6)]
    write_undistorted(tmp_path / "u", enumerate(frames), LENS, fov_mask(CAMERA), 3)
    folder = read_undistorted(tmp_path / "u")
    with pytest.raises(SfmError, match=r"noise\.mp4: SfM registered 0 of 6 frames"):
        reconstruct_frames(
            folder.images,
            folder.image_names(),
            folder.mask_path,
            folder.camera().K,
            tmp_path / "sfm",
            SfmOptions(retries=()),
            source="noise.mp4",
        )
    assert not (tmp_path / "sfm").exists()


def test_models_are_chosen_by_the_checks_before_their_size():
    """A larger model failing a check loses to a smaller one passing them all (issue 10: the
    discarded smaller model matched the reference path four times better)."""
    large = {"problems": "mean track length 3.1 (< 4.0)", "registered": 210}
    large |= {"mean_track_length": 3.1, "mean_reprojection_error_px": 0.6}
    small = {"problems": "", "registered": 160, "mean_track_length": 6.0}
    small |= {"mean_reprojection_error_px": 0.7}
    assert max([large, small], key=preference) is small
    longer = small | {"mean_track_length": 8.0}
    assert max([small, longer], key=preference) is longer


def test_feature_scale_is_frame_pixels_per_feature_pixel():
    assert feature_scale(1920, 1080, 960) == 2.0
    assert feature_scale(320, 288, 960) == 1.0


def test_contrast_normalisation_raises_lightness_contrast_and_keeps_names(tmp_path):
    rng = np.random.default_rng(1)
    flat = (120 + 8 * rng.random((64, 80, 1))).repeat(3, axis=2).astype(np.uint8)
    assert cv2.imwrite(str(tmp_path / "000003.png"), flat)
    normalise_contrast(tmp_path, ["000003.png"], 2.0, tmp_path / "clahe")
    out = cv2.imread(str(tmp_path / "clahe" / "000003.png"))
    assert out.shape == flat.shape
    assert out[..., 1].std() > 2 * flat[..., 1].std()


def test_contrast_normalisation_on_two_threads_writes_the_same_frames(tmp_path):
    rng = np.random.default_rng(2)
    names = [f"{index:06d}.png" for index in range(6)]
    for name in names:
        assert cv2.imwrite(str(tmp_path / name), rng.integers(90, 140, (48, 64, 3), np.uint8))
    normalise_contrast(tmp_path, names, 2.0, tmp_path / "one", threads=1)
    normalise_contrast(tmp_path, names, 2.0, tmp_path / "two", threads=2)
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    (tmp_path / "000009.png").write_bytes(b"not an image")
    with pytest.raises(SfmError, match="000009.png: cannot be read"):
        normalise_contrast(tmp_path, ["000009.png"], 2.0, tmp_path / "bad", threads=2)


def test_on_quality_failure_warns_or_stops_with_the_reason(reconstruction, tmp_path, caplog):
    _, _, _, folder = reconstruction
    strict = {"retries": (), "min_mean_track_length": 1000.0}
    arguments = (folder.images, folder.image_names(), folder.mask_path, folder.camera().K)
    with pytest.raises(SfmError, match=r"fails the quality checks: mean track length"):
        reconstruct_frames(
            *arguments, tmp_path / "stop", SfmOptions(**strict, on_quality_failure="stop")
        )
    assert not (tmp_path / "stop").exists()
    quality = reconstruct_frames(*arguments, tmp_path / "warn", SfmOptions(**strict), source="v")
    chosen = quality[quality["chosen"]].iloc[0]
    assert chosen["problems"].startswith("mean track length")
    assert "v: the best of 1 checked SfM models" in caplog.text
    assert len(read_model(tmp_path / "warn").frame_index) == FRAMES
    with pytest.raises(ValueError, match="on_quality_failure"):
        SfmOptions(on_quality_failure="ignore")


def test_quality_table_has_a_row_per_piece_and_the_times(reconstruction):
    _, quality, _, _ = reconstruction
    assert list(quality["attempt"]) == [0] and list(quality["piece"]) == [0]  # passed: no retry
    assert quality["chosen"].sum() == 1 and quality["dropped_frames"].item() == 0
    assert quality["model_registered"].item() == quality["registered"].item() == FRAMES
    assert (quality["sfm_s"] >= quality["mapping_s"] - 1e-9).all() and (
        quality["mapping_s"] > 0
    ).all()
    assert (quality["matching_s"] > 0).all() and (quality["extraction_s"] > 0).all()


def test_figure_is_a_png_with_the_frames(reconstruction, tmp_path):
    model, quality, _, folder = reconstruction
    sfm_figure(
        model, folder.read_image, quality[quality["chosen"]].iloc[0], tmp_path / "f.png", "t"
    )
    image = Image.open(tmp_path / "f.png")
    assert image.format == "PNG" and image.size[0] > 1000
    assert np.asarray(image.convert("L")).std() > 10


def test_incremental_mapper_registers_the_video_with_the_fixed_camera(reconstruction, tmp_path):
    """``mapper: incremental`` (COLMAP's, the default being the global one that the fixture
    ran) on the same frames: every frame, K unchanged, path within 1 % of the true path."""
    _, _, video, folder = reconstruction
    quality = reconstruct_folder(folder, tmp_path / "sfm", SfmOptions(mapper="incremental"))
    model = read_model(tmp_path / "sfm")
    assert quality[quality["chosen"]].iloc[0]["registered"] == FRAMES
    np.testing.assert_allclose(model.K, CAMERA.K, atol=1e-9)
    assert path_error_percent(model, video) < 1.0
    with pytest.raises(ValueError, match="sfm.mapper"):
        SfmOptions(mapper="hierarchical")


def test_global_mapping_on_every_track_gives_the_same_model(reconstruction, tmp_path):
    """The fixture positioned the cameras on the longest tracks only (``tracks_per_view`` 150,
    the rest retriangulated); on every track (null) the camera path and points agree."""
    from endodepth.training_data.sfm import _global_mapping_options

    mapper = _global_mapping_options(SfmOptions(), seed=0, threads=1).mapper
    assert mapper.track_required_tracks_per_view == SfmOptions().tracks_per_view == 150
    subset, quality, video, folder = reconstruction
    every = reconstruct_folder(folder, tmp_path / "sfm", SfmOptions(tracks_per_view=None))
    full = read_model(tmp_path / "sfm")
    assert every[every["chosen"]].iloc[0]["registered"] == FRAMES
    assert path_error_percent(full, video) < 1.0 and path_error_percent(subset, video) < 1.0
    points = quality[quality["chosen"]].iloc[0]["points"]
    assert abs(points - every[every["chosen"]].iloc[0]["points"]) <= 0.05 * points


@pytest.fixture(scope="module")
def split_reconstruction(tmp_path_factory):
    """A video whose texture changes at frame 12 (the terrain rendered with another seed): no
    frame matches across the change, so SfM gives two models."""
    root = tmp_path_factory.mktemp("split")
    first, second = render_terrain(FRAMES, seed=7), render_terrain(FRAMES, seed=8)
    frames = np.concatenate([first.frames[:12], second.frames[12:]])
    write_undistorted(root / "undistorted", enumerate(frames), LENS, fov_mask(CAMERA), 3)
    folder = read_undistorted(root / "undistorted")
    quality = reconstruct_folder(folder, root / "sfm", SfmOptions(retries=()))
    return read_model(root / "sfm"), quality, first, root / "sfm"


def test_a_split_video_keeps_each_model_as_a_segment(split_reconstruction):
    model, quality, video, folder = split_reconstruction
    kept = quality[quality["segment"] >= 0].sort_values("segment")
    assert list(kept["segment"]) == [0, 1] and kept["registered"].sum() == FRAMES
    assert kept["chosen"].tolist() == [True, False]
    assert (folder / "segments/1/points3D.bin").is_file()
    np.testing.assert_array_equal(model.frame_index, np.arange(FRAMES))
    halves = model.segment[:12], model.segment[12:]
    assert len(set(halves[0])) == len(set(halves[1])) == 1 and halves[0][0] != halves[1][0]
    assert model.points["point"].is_unique
    frame_segment = model.segment[model.observations["frame_pos"].to_numpy()]
    point_segment = model.points.set_index("point").loc[model.observations["point"], "segment"]
    np.testing.assert_array_equal(frame_segment, point_segment.to_numpy())
    for s in (0, 1):
        part = SfmModel(
            frame_index=model.frame_index[model.segment == s],
            image_names=[],
            cam_from_world=model.cam_from_world[model.segment == s],
            K=model.K,
            width=model.width,
            height=model.height,
            points=model.points,
            observations=model.observations,
        )
        assert path_error_percent(part, video) < 1.0


def test_joined_segments_reproject_onto_their_keypoints(split_reconstruction):
    model, _, _, _ = split_reconstruction
    xyz = model.points.set_index("point").loc[model.observations["point"], ["x", "y", "z"]]
    frame_pos = model.observations["frame_pos"].to_numpy()
    uv = np.empty((len(frame_pos), 2))
    for j in np.unique(frame_pos):
        rows = frame_pos == j
        uv[rows] = project(transform(model.cam_from_world[j], xyz.to_numpy()[rows]), model.K)[0]
    error = np.linalg.norm(uv - model.observations[["u", "v"]].to_numpy(), axis=1)
    assert np.median(error) < 0.5 and np.percentile(error, 99) < 4.0


def test_segments_are_the_chosen_attempts_models_by_size_then_first_frame():
    table = pd.DataFrame(
        {
            "attempt": [0, 0, 1, 1, 1, 1, 1],
            "model": [0, 1, 0, 1, 2, 3, 3],
            "piece": [0, 0, 0, 0, 0, 0, -1],
            "registered": [60, 30, 50, 9, 20, 25, 40],
            "first_frame": [0, 60, 40, 0, 90, 10, 100],
            "chosen": [False, False, True, False, False, False, False],
        }
    )
    np.testing.assert_array_equal(segment_rows(table, 10), [-1, -1, 0, -1, 2, 1, -1])
    np.testing.assert_array_equal(segment_rows(table, 100), [-1, -1, 0, -1, -1, -1, -1])
    none = table.assign(chosen=False)
    np.testing.assert_array_equal(segment_rows(none, 10), [-1] * 7)


def test_the_failure_bar_counts_the_frames_of_every_segment(split_reconstruction):
    _, quality, _, _ = split_reconstruction
    options = SfmOptions(fail_registered_fraction=0.9)
    check_chosen(quality, True, options, "split")  # 24 of 24 frames in two segments
    alone = quality.assign(segment=segment_rows(quality, FRAMES))
    with pytest.raises(SfmError, match="split: SfM registered 12 of 24 frames"):
        check_chosen(alone, True, options, "split")


def matched_distances(database) -> set[int]:
    """Frame distances of the image pairs that sequential matching stored in ``database``."""
    with sqlite3.connect(database) as connection:
        pair_ids = [row[0] for row in connection.execute("SELECT pair_id FROM matches")]
    largest_image_id = 2147483647  # COLMAP's pair id: image_id1 * this + image_id2
    return {pair % largest_image_id - pair // largest_image_id for pair in pair_ids}


@pytest.mark.parametrize(("quadratic", "distances"), [(False, {1, 2, 3}), (True, {1, 2, 4})])
def test_quadratic_overlap_replaces_the_linear_neighbours(
    reconstruction, tmp_path, quadratic, distances
):
    """The schema's description of ``overlap`` and ``quadratic_overlap`` (pycolmap 4.2.1)."""
    folder = reconstruction[3]
    options = SfmOptions(overlap=3, quadratic_overlap=quadratic)
    database = tmp_path / "database.db"
    K = folder.camera().K
    _extract(database, folder.images, folder.image_names(), folder.mask_path, K, options, 1)
    _match(database, options, 1)
    assert matched_distances(database) == distances


@pytest.fixture(scope="module")
def shuffled_tail(tmp_path_factory):
    """A small synthetic cavity video (frames 8-39 of a rendered 48) whose tail is spliced from
    before its start, shuffled (frames 3, 0, 6, 1, 5, 2, 7, 4): the tail is registered near
    the start, far from the frame before it, and shares little with that frame."""
    root = tmp_path_factory.mktemp("shuffled")
    options = SyntheticOptions(frames=48, width=240, height=216, calibration_frames=8)
    synthesize_subject("splice", options, root / "subject")
    truth = read_truth(root / "subject/truth")
    order = [*range(8, 40), 3, 0, 6, 1, 5, 2, 7, 4]
    frames = read_frames(root / "subject/video.mp4")[order]
    write_undistorted(root / "u", enumerate(frames), truth.camera, fov_mask(truth.camera), 3)
    folder = read_undistorted(root / "u")
    sfm = SfmOptions(retries=(), first_octave=0)
    quality = reconstruct_folder(folder, root / "sfm", sfm)
    return read_model(root / "sfm"), quality, truth.cam_from_world[order]


def test_a_spliced_shuffled_tail_is_cut_off_by_the_jump_check(shuffled_tail):
    model, quality, cam_from_world = shuffled_tail
    chosen = quality[quality["chosen"]].iloc[0]
    assert chosen["model_registered"] == 40  # the mapper registered the tail ...
    np.testing.assert_array_equal(model.frame_index, np.arange(32))  # ... the checks took it out
    assert chosen["dropped_frames"] == 8 and chosen["registered"] == 32
    assert "cut before 32: the camera jumps" in chosen["dropped"]
    assert "32-39: in a piece of 8 frames between cuts (< 10)" in chosen["dropped"]
    true_centres = invert(cam_from_world[:32])[:, :3, 3]
    centres = invert(model.cam_from_world)[:, :3, 3]
    assert sfm_path_error(centres, true_centres) < 1.0


def test_fast_motion_is_not_cut(tmp_path):
    """After frame 11 the video takes every third rendered frame: steps three times the
    median, jumps for a step limit of 2.5, but the frames on either side share their points."""
    video = render_terrain(36, seed=7)
    order = [*range(12), *range(12, 36, 3)]
    write_undistorted(tmp_path / "u", enumerate(video.frames[order]), LENS, fov_mask(CAMERA), 3)
    folder = read_undistorted(tmp_path / "u")
    options = SfmOptions(retries=(), max_step_ratio=2.5)
    quality = reconstruct_folder(folder, tmp_path / "sfm", options)
    checks = check_frames(pycolmap.Reconstruction(tmp_path / "sfm"), 1.0, 30, 2.0, 2.5, 0.1, 10)
    jumps = checks.frames[checks.frames["step_ratio"] > 2.5]
    assert len(jumps) >= 4 and (jumps["shared_fraction"] > 0.3).all()
    assert (
        quality["dropped_frames"].sum() == 0 and len(read_model(tmp_path / "sfm").frame_index) == 20
    )


def test_frames_with_few_observations_or_a_high_error_leave_the_model(reconstruction):
    _, _, _, folder = reconstruction
    raw = pycolmap.Reconstruction(folder.images.parent.parent / "sfm")
    observations = check_frames(raw, 1.0, 0, 2.0, 10.0, 0.1, 2).frames["observations"]
    limit = int(observations.iloc[10]) + 1  # frame 10 observes fewer than that
    checks = check_frames(raw, 1.0, limit, 100.0, 10.0, 0.1, 2)
    few = checks.frames[checks.frames["observations"] < limit]
    assert (few["piece"] == -1).all() and few["reason"].str.contains("inlier observations").all()
    assert 10 in set(few["frame"])
    bad = pycolmap.Reconstruction(raw)
    image = next(bad.image(i) for i in bad.reg_image_ids() if bad.image(i).name == "000005.png")
    pose = image.cam_from_world()
    nudged = pycolmap.Rigid3d(pose.rotation, pose.translation + np.array([0.3, 0.0, 0.0]))
    bad.frame(image.frame_id).set_cam_from_world(image.camera_id, nudged)
    checks = check_frames(bad, 1.0, 0, 2.0, 10.0, 0.1, 2)
    row = checks.frames.set_index("frame").loc[5]
    assert row["piece"] == -1 and row["reason"].startswith("reprojection error")
    assert (checks.frames.set_index("frame").drop(index=5)["reason"] == "").all()
    kept = piece(bad, checks.pieces[0])
    assert "000005.png" not in {kept.image(i).name for i in kept.reg_image_ids()}
    assert min(len(p.track.elements) for p in kept.points3D.values()) >= 2


def test_matching_in_processes_gives_the_one_thread_matches(reconstruction, tmp_path):
    """The deterministic mode's matching on two threads (two processes, each a run of pairs)
    writes the same matches and verified geometries as on one."""
    folder = reconstruction[3]
    options = SfmOptions()
    features = tmp_path / "features.db"
    K = folder.camera().K
    _extract(features, folder.images, folder.image_names(), folder.mask_path, K, options, 1)
    tables = []
    for threads in (1, 2):
        match_features(features, tmp_path / f"matches{threads}.db", options, threads)
        with contextlib.closing(sqlite3.connect(tmp_path / f"matches{threads}.db")) as db:
            tables.append(
                [
                    sorted(db.execute(f"SELECT * FROM {table}"))
                    for table in ("matches", "two_view_geometries")
                ]
            )
    assert len(tables[0][0]) > 50 and tables[0] == tables[1]
