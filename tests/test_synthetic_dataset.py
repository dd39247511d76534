"""The synthetic dataset: determinism, file formats, landmarks on the CT surface, a trajectory that
stays inside the cavity and views that overlap, texture that SIFT can use."""

import json
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
import pytest
import trimesh
import yaml
from scipy.signal import find_peaks

from endodepth.camera import fov_mask, pixel_rays, project_points
from endodepth.geometry import invert, rotation_angle_deg, transform
from endodepth.poses import POSE_COLUMNS
from endodepth.synthetic.anatomy import make_anatomy
from endodepth.synthetic.dataset import (
    OUTPUTS,
    SyntheticOptions,
    subject_generators,
    subject_section,
    synthesize_subject,
)
from endodepth.synthetic.endoscope import make_endoscope
from endodepth.synthetic.landmarks import LANDMARK_COLUMNS, pick_landmarks
from endodepth.synthetic.render import Light, Renderer, make_scene
from endodepth.synthetic.sensor import Sensor
from endodepth.synthetic.texture import make_slopes, make_texture
from endodepth.synthetic.trajectory import make_trajectory
from endodepth.synthetic.truth import read_truth
from endodepth.video import read_frames

SMALL = SyntheticOptions(frames=30, width=160, height=144, calibration_frames=8, landmark_frames=5)
SUBJECTS = ["patient1", "patient2", "patient3", "patient4", "patient5", "cadaver1"]


def all_files(folder):
    return sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def small_subject(tmp_path_factory):
    folder = tmp_path_factory.mktemp("patient1")
    synthesize_subject("patient1", SMALL, folder)
    return folder


def test_same_seed_gives_byte_identical_files(small_subject, tmp_path):
    synthesize_subject("patient1", SMALL, tmp_path)
    files = all_files(small_subject)
    assert files == all_files(tmp_path)
    assert {str(f) for f in files} >= set(OUTPUTS) | {"truth/depth.npz", "truth/poses.parquet"}
    for name in files:
        assert (small_subject / name).read_bytes() == (tmp_path / name).read_bytes(), name


def test_different_seeds_and_subjects_give_different_anatomy():
    def vertices(seed, subject):
        return make_anatomy(subject_generators(seed, subject)["anatomy"]).vertices

    reference = vertices(1, "patient1")
    for other in (vertices(2, "patient1"), vertices(1, "patient2")):
        assert other.shape != reference.shape or np.abs(other - reference).max() > 1.0


def test_files_follow_the_documented_formats(small_subject):
    truth = read_truth(small_subject / "truth")
    camera = truth.camera
    description = json.loads((small_subject / "truth/camera.json").read_text())
    assert set(description["K"]) == {"fx", "fy", "cx", "cy"} and len(description["distortion"]) == 5
    poses = pd.read_parquet(small_subject / "truth/poses.parquet")
    assert list(poses.columns) == ["frame", *POSE_COLUMNS] and poses["frame"].tolist() == list(
        range(30)
    )
    assert truth.depth.shape == (30, 144, 160) and truth.depth.dtype == np.float32
    assert (truth.depth[:, ~fov_mask(camera)] == 0).all()
    assert (truth.depth[:, fov_mask(camera)] > 0).mean() > 0.99
    video = read_frames(small_subject / "video.mp4")
    assert video.shape == (30, 144, 160, 3)
    outside = cv2.dilate(fov_mask(camera).astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    assert video[:, outside].max() < 30  # black border (up to codec ringing)
    assert read_frames(small_subject / "calibration.mp4").shape == (8, 144, 160, 3)
    mesh = trimesh.load(small_subject / "ct_surface.ply", process=False)
    assert mesh.is_watertight and len(mesh.faces) >= 100_000


def test_landmarks_are_on_the_ct_surface_where_the_pixel_looks(small_subject):
    truth = read_truth(small_subject / "truth")
    camera = truth.camera
    landmarks = pd.read_csv(small_subject / "landmarks.csv")
    assert list(landmarks.columns) == LANDMARK_COLUMNS
    assert landmarks["frame"].nunique() == 5 and landmarks.groupby("frame").size().eq(4).all()
    frames = np.sort(landmarks["frame"].unique())
    assert frames[0] > 0 and frames[-1] < 29 and np.diff(frames).min() >= 4
    radius = np.linalg.norm(landmarks[["u", "v"]].to_numpy() - camera.fov_centre, axis=1)
    assert radius.max() < 0.7 * camera.fov_radius
    mesh = trimesh.load(small_subject / "ct_surface.ply", process=False)
    points = landmarks[["x_mm", "y_mm", "z_mm"]].to_numpy()
    scene = make_scene(mesh.vertices, mesh.faces)
    distance = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    assert distance.max() < 1e-3
    # the CT point projects near the clicked pixel: picking noise, not a wrong frame or pose
    error = []
    for row, point in zip(landmarks.itertuples(), points, strict=True):
        uv, z = project_points(transform(truth.cam_from_world[row.frame], point)[None], camera)
        assert z[0] > 0
        error.append(np.linalg.norm(uv[0] - [row.u, row.v]) * 5.0 / z[0])  # px at 5 mm depth
        # near, well-lit tissue (the pick noise moves the CT point by about 0.5 mm)
        view = truth.depth[np.searchsorted(truth.frames, row.frame)]
        assert z[0] <= SMALL.landmark_max_depth_ratio * np.median(view[view > 0]) + 2.0
    assert 0.2 < np.median(error) < 10.0


def test_landmarks_lie_no_deeper_than_the_depth_limit(small_subject):
    """Noise-free picks, so each CT point is the surface point its pixel sees; a tight limit
    (1.2 x the median depth) that picks without the limit exceed (up to 2.5 x here)."""
    truth = read_truth(small_subject / "truth")
    mesh = trimesh.load(small_subject / "ct_surface.ply", process=False)
    frames = np.arange(2, 28, 5)

    def deepest_ratio(max_depth_ratio: float) -> float:
        landmarks = pick_landmarks(
            np.random.default_rng(0),
            make_scene(mesh.vertices, mesh.faces),
            truth.camera,
            truth.cam_from_world,
            truth.depth,
            frames,
            per_frame=2,
            pixel_noise_px=0.0,
            surface_noise_mm=0.0,
            max_depth_ratio=max_depth_ratio,
        )
        ratios = []
        for row in landmarks.itertuples():
            point = np.array([row.x_mm, row.y_mm, row.z_mm])
            view = truth.depth[row.frame]
            z = transform(truth.cam_from_world[row.frame], point)[2]
            ratios.append(z / np.median(view[view > 0]))
        return max(ratios)

    assert deepest_ratio(1.2) <= 1.2 + 1e-4
    assert deepest_ratio(100.0) > 1.2


CONFIG = yaml.safe_load((Path(__file__).parents[1] / "config/config.yaml").read_text())


def subject_options(subject: str) -> SyntheticOptions:
    """The default config's options of ``subject`` (its look laid over the section)."""
    return SyntheticOptions.from_config(subject_section(CONFIG["synthetic"], subject))


@pytest.mark.parametrize("subject", [*SUBJECTS, "dev1", "dev2", "dev3"])
def test_trajectory_stays_inside_the_cavity_away_from_the_wall(subject):
    config = subject_options(subject)
    rng = subject_generators(config.seed, subject)
    anatomy = make_anatomy(rng["anatomy"], kind=config.anatomy)
    poses = make_trajectory(rng["trajectory"], anatomy, config.frames, config.mean_step_mm)
    centres = invert(poses)[:, :3, 3]
    scene = make_scene(anatomy.vertices, anatomy.triangles)
    clearance = scene.compute_distance(o3d.core.Tensor(centres.astype(np.float32))).numpy()
    assert clearance.min() > 1.5
    occupancy = scene.compute_occupancy(o3d.core.Tensor(centres.astype(np.float32))).numpy()
    assert occupancy.all()
    step = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    assert step.max() < 1.0 and step.max() > 2.0 * step.min()  # mm per frame, varying
    angles = np.array(
        [
            rotation_angle_deg(b[:3, :3] @ a[:3, :3].T)
            for a, b in zip(poses[:-1], poses[1:], strict=True)
        ]
    )
    assert angles.max() < 5.0 and angles.sum() > 20.0


@pytest.fixture(scope="module")
def patient3_views():
    config = SyntheticOptions()
    rng = subject_generators(config.seed, "patient3")
    anatomy = make_anatomy(rng["anatomy"])
    camera = make_endoscope(rng["endoscope"], config.width, config.height)
    poses = make_trajectory(rng["trajectory"], anatomy, config.frames, config.mean_step_mm)
    texture = make_texture(rng["texture"], anatomy.length)
    slopes = make_slopes(rng["relief"], anatomy.length)
    renderer = Renderer(anatomy, texture, camera, Light(), slopes)
    return camera, poses, renderer


@pytest.mark.parametrize("gap", [5, 30])
def test_frames_up_to_30_apart_share_much_of_the_view(patient3_views, gap):
    camera, poses, renderer = patient3_views
    overlap = []
    for j in (10, 50):
        depth_j = renderer.render(poses[j]).depth
        depth_k = renderer.render(poses[j + gap]).depth
        inside = fov_mask(camera)
        points = pixel_rays(camera)[inside] * depth_j[inside][:, None]
        T_k_from_j = poses[j + gap] @ invert(poses[j])
        uv, z = project_points(transform(T_k_from_j, points), camera)
        pixel = np.round(np.where(z[:, None] > 0.1, uv, -1)).astype(int)
        ok = (z > 0.1) & (pixel >= 0).all(1) & (pixel < [camera.width, camera.height]).all(1)
        seen = np.zeros(len(z), dtype=bool)
        seen[ok] = fov_mask(camera)[pixel[ok, 1], pixel[ok, 0]]
        seen[ok] &= np.abs(depth_k[pixel[ok, 1], pixel[ok, 0]] - z[ok]) < 0.05 * z[ok]
        overlap.append(seen.mean())
    assert min(overlap) > (0.6 if gap == 5 else 0.25)


def test_texture_gives_sift_hundreds_of_features(patient3_views):
    camera, poses, renderer = patient3_views
    sift = cv2.SIFT_create()
    mask = fov_mask(camera).astype(np.uint8) * 255
    sensor = Sensor(camera)
    rng = np.random.default_rng(0)
    counts = []
    for pose in poses[::20]:
        frame = sensor.capture(renderer.render(pose).radiance, rng)
        counts.append(len(sift.detect(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), mask)))
    assert np.median(counts) >= 300, counts


def test_unknown_config_key_is_named():
    with pytest.raises(ValueError, match="framez"):
        SyntheticOptions.from_config({"framez": 3})


def test_trajectory_too_long_for_the_cavity_is_reported():
    rng = subject_generators(1, "patient1")
    anatomy = make_anatomy(rng["anatomy"])
    with pytest.raises(ValueError, match="synthetic.frames"):
        make_trajectory(rng["trajectory"], anatomy, 1000)


def test_round_trip_comes_back_past_the_same_tissue_from_other_poses():
    config = SyntheticOptions()
    rng = subject_generators(config.seed, "cadaver1")
    anatomy = make_anatomy(rng["anatomy"])
    poses = make_trajectory(rng["trajectory"], anatomy, 200, config.mean_step_mm, round_trip=True)
    centres = invert(poses)[:, :3, 3]
    way_in, way_back = slice(0, 100), slice(199, 99, -1)  # frame i and frame 199 - i
    assert np.linalg.norm(centres[0] - centres[99]) > 10.0  # mm in, then out again
    assert np.linalg.norm(centres[way_in] - centres[way_back], axis=1).max() < 2.0
    view_in, view_back = poses[way_in, 2, :3], poses[way_back, 2, :3]  # optical axes
    angles = np.degrees(np.arccos(np.clip(np.sum(view_in * view_back, axis=1), -1.0, 1.0)))
    assert np.median(angles) > 2.0  # other poses, not the same frames replayed


def test_the_unlike_development_subject_differs_from_the_test_patients_in_camera_and_anatomy():
    """dev3's look (config/config.yaml): another frame size, a wider lens with stronger
    distortion whose view circle the frame cuts, a wider tube with regular folds."""
    looks = {}
    for subject in ["patient1", "patient4", "dev3"]:
        options = subject_options(subject)
        rng = subject_generators(options.seed, subject)
        anatomy = make_anatomy(rng["anatomy"], kind=options.anatomy)
        scope = options.endoscope
        camera = make_endoscope(
            rng["endoscope"],
            options.width,
            options.height,
            scope.focal_px,
            scope.k1,
            scope.fov_radius,
        )
        looks[subject] = (camera, anatomy)
    dev_camera, dev_anatomy = looks["dev3"]
    assert (dev_camera.width, dev_camera.height) == (400, 320)
    mask = fov_mask(dev_camera)  # the view circle is cut by all four sides of the frame
    assert mask[:, 0].mean() > 0.5 and mask[0].mean() > 0.5 and not mask[0, 0]
    for patient in ["patient1", "patient4"]:
        camera, anatomy = looks[patient]
        assert not fov_mask(camera)[:, 0].any() and fov_mask(camera).mean() < mask.mean() - 0.1
        view = lambda c: np.degrees(2 * np.arctan(c.width / 2 / c.fx))  # noqa: E731
        assert view(dev_camera) > view(camera) + 10.0
        assert dev_camera.distortion[0] < camera.distortion[0]
        assert np.median(dev_anatomy.min_radius) > 1.4 * np.median(anatomy.min_radius)
    # regular folds: the narrowest radius along the passage dips every 6-10 mm
    s = dev_anatomy.s
    inner = (s > 15) & (s < dev_anatomy.length - 15)
    spacing_mm = s[1] - s[0]
    dips, _ = find_peaks(-dev_anatomy.min_radius[inner], prominence=0.5, distance=4 / spacing_mm)
    spacing = np.diff(s[inner][dips])
    assert len(spacing) > 8 and 5.0 < np.median(spacing) < 11.0
