"""One synthetic subject end to end: anatomy, texture, endoscope, trajectory, video, calibration
video, landmarks, ground truth and contact sheet (rule ``synthesize``; docs/synthetic.md).

Every random choice comes from a ``numpy.random.Generator(PCG64)`` seeded by
``SeedSequence([seed, zlib.crc32(subject)])``, one child per part, so the same seed gives
byte-identical files and changing, e.g., the number of frames keeps the anatomy.
"""

from __future__ import annotations

import logging
import os
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from endodepth.atomic import atomic_path
from endodepth.camera import write_camera
from endodepth.options import StageOptions
from endodepth.synthetic.anatomy import make_anatomy, write_ply
from endodepth.synthetic.checkerboard import Board, calibration_video
from endodepth.synthetic.contact_sheet import contact_sheet
from endodepth.synthetic.endoscope import make_endoscope
from endodepth.synthetic.landmarks import evaluation_frames, pick_landmarks
from endodepth.synthetic.render import Light, Renderer
from endodepth.synthetic.sensor import Sensor
from endodepth.synthetic.texture import make_slopes, make_texture
from endodepth.synthetic.trajectory import make_trajectory
from endodepth.synthetic.truth import write_depth, write_poses
from endodepth.video import write_image, write_video

__all__ = [
    "OUTPUTS",
    "EndoscopeOptions",
    "LightOptions",
    "SyntheticOptions",
    "TissueOptions",
    "subject_generators",
    "subject_section",
    "synthesize_subject",
]

log = logging.getLogger(__name__)

OUTPUTS = ("video.mp4", "calibration.mp4", "ct_surface.ply", "landmarks.csv", "contact_sheet.png")
_PARTS = (
    "anatomy",
    "texture",
    "endoscope",
    "trajectory",
    "video_noise",
    "calibration_poses",
    "calibration_noise",
    "landmarks",
    "relief",
)


@dataclass(frozen=True)
class EndoscopeOptions(StageOptions):
    """Ranges the subject's endoscope is drawn from (config ``synthetic.endoscope``;
    :func:`endodepth.synthetic.endoscope.make_endoscope`)."""

    section: ClassVar[str] = "synthetic.endoscope"

    focal_px: tuple[float, float] = (150.0, 172.0)
    k1: tuple[float, float] = (-0.34, -0.22)
    fov_radius: tuple[float, float] = (0.44, 0.48)


@dataclass(frozen=True)
class LightOptions(StageOptions):
    """The light at the tip and the sensor's exposure (config ``synthetic.light``;
    :class:`endodepth.synthetic.render.Light`, :class:`endodepth.synthetic.sensor.Sensor`)."""

    section: ClassVar[str] = "synthetic.light"

    emission_exponent: float = 1.5
    specular: float = 0.6
    shininess: float = 30.0
    vignetting: float = 0.35
    exposure_target: float = 0.55


@dataclass(frozen=True)
class TissueOptions(StageOptions):
    """The mucosa's colour and vessel density (config ``synthetic.tissue``;
    :func:`endodepth.synthetic.texture.make_texture`)."""

    section: ClassVar[str] = "synthetic.tissue"

    mucosa_rgb: tuple[float, float, float] = (0.86, 0.52, 0.46)
    vessels_per_cm2: float = 28.0


@dataclass(frozen=True)
class SyntheticOptions(StageOptions):
    """Options of :func:`synthesize_subject` (config section ``synthetic``, meaning in the schema)."""

    section: ClassVar[str] = "synthetic"

    seed: int = 20190101
    frames: int = 100
    width: int = 320
    height: int = 288
    fps: float = 25.0
    mean_step_mm: float = 0.15
    calibration_frames: int = 48
    landmark_frames: int = 20
    landmarks_per_frame: int = 4
    landmark_pixel_noise_px: float = 1.5
    landmark_surface_noise_mm: float = 0.5
    landmark_max_depth_ratio: float = 2.5
    board: Board = Board()
    anatomy: str = "sinus"
    endoscope: EndoscopeOptions = EndoscopeOptions()
    light: LightOptions = LightOptions()
    tissue: TissueOptions = TissueOptions()


def subject_section(section: dict, subject: str) -> dict:
    """Config section ``synthetic`` as it applies to ``subject``: the subject's entry of
    ``section["subjects"]`` (if any) laid over the rest, nested sections key by key, without
    ``subjects`` (so ``SyntheticOptions.from_config`` takes it)."""
    merged = {key: value for key, value in section.items() if key != "subjects"}
    for key, value in section.get("subjects", {}).get(subject, {}).items():
        merged[key] = merged.get(key, {}) | value if isinstance(value, dict) else value
    return merged


def subject_generators(seed: int, subject: str) -> dict[str, np.random.Generator]:
    """One independent ``Generator(PCG64)`` per part, from the base seed and the subject name."""
    sequence = np.random.SeedSequence([seed, zlib.crc32(subject.encode("utf-8"))])
    return {
        part: np.random.Generator(np.random.PCG64(child))
        for part, child in zip(_PARTS, sequence.spawn(len(_PARTS)), strict=True)
    }


class _Progress:
    """Periodic log lines with rates."""

    def __init__(self, what: str, total: int) -> None:
        self.what, self.total, self.start = what, total, time.perf_counter()

    def update(self, done: int) -> None:
        if done % 25 == 0 or done == self.total:
            elapsed = time.perf_counter() - self.start
            log.info("%s %d/%d (%.1f frames/s)", self.what, done, self.total, done / elapsed)


def synthesize_subject(
    subject: str, options: SyntheticOptions, folder: str | os.PathLike
) -> dict[str, float]:
    """Write all files of ``subject`` into ``folder`` (see :data:`OUTPUTS` and ``truth/``).

    Returns the seconds spent per part.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = subject_generators(options.seed, subject)
    seconds: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(part: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[part] = now - clock
        clock = now

    anatomy = make_anatomy(rng["anatomy"], kind=options.anatomy)
    with atomic_path(folder / "ct_surface.ply") as path:
        write_ply(str(path), anatomy.vertices, anatomy.triangles)
    log.info(
        "%s: cavity %.0f mm long, %d triangles", subject, anatomy.length, len(anatomy.triangles)
    )
    lap("anatomy")
    tissue = options.tissue
    texture = make_texture(
        rng["texture"],
        anatomy.length,
        vessels_per_cm2=tissue.vessels_per_cm2,
        mucosa_rgb=tissue.mucosa_rgb,
    )
    lap("texture")
    scope = options.endoscope
    camera = make_endoscope(
        rng["endoscope"],
        options.width,
        options.height,
        focal_range=scope.focal_px,
        k1_range=scope.k1,
        fov_radius_range=scope.fov_radius,
    )
    cam_from_world = make_trajectory(
        rng["trajectory"], anatomy, options.frames, mean_step_mm=options.mean_step_mm
    )
    slopes = make_slopes(rng["relief"], anatomy.length)
    light = options.light
    renderer = Renderer(
        anatomy,
        texture,
        camera,
        Light(light.emission_exponent, light.specular, light.shininess),
        slopes,
    )
    lap("setup")

    sensor = Sensor(camera, vignetting=light.vignetting, target=light.exposure_target)
    frames, depth = [], []
    progress = _Progress(f"{subject}: rendered video frames", options.frames)
    for index, pose in enumerate(cam_from_world):
        view = renderer.render(pose)
        frames.append(sensor.capture(view.radiance, rng["video_noise"]))
        depth.append(view.depth)
        progress.update(index + 1)
    frames, depth = np.stack(frames), np.stack(depth)
    lap("render video")
    with atomic_path(folder / "video.mp4") as path:
        write_video(path, frames, options.fps)
    lap("encode video")

    cam_from_board, calibration = calibration_video(
        camera,
        options.board,
        options.calibration_frames,
        rng["calibration_poses"],
        rng["calibration_noise"],
    )
    with atomic_path(folder / "calibration.mp4") as path:
        write_video(path, calibration, options.fps)
    lap("calibration video")

    landmarks = pick_landmarks(
        rng["landmarks"],
        renderer.scene,
        camera,
        cam_from_world,
        depth,
        evaluation_frames(options.frames, options.landmark_frames),
        options.landmarks_per_frame,
        options.landmark_pixel_noise_px,
        options.landmark_surface_noise_mm,
        options.landmark_max_depth_ratio,
    )
    with atomic_path(folder / "landmarks.csv") as path:
        landmarks.to_csv(path, index=False, float_format="%.4f")
    lap("landmarks")

    truth = folder / "truth"
    staging = folder / ".truth.tmp"
    staging.mkdir(exist_ok=True)
    write_camera(staging / "camera.json", camera)
    write_poses(staging / "poses.parquet", cam_from_world)
    write_poses(staging / "calibration_poses.parquet", cam_from_board)
    write_depth(staging / "depth.npz", depth)
    if truth.exists():
        for leftover in truth.iterdir():
            leftover.unlink()
        truth.rmdir()
    os.replace(staging, truth)
    lap("truth")

    sheet = contact_sheet(
        f"{subject}: fx {camera.fx:.1f} px, k1 {camera.distortion[0]:.3f}, "
        f"{anatomy.length:.0f} mm {options.anatomy} cavity, {options.frames} frames",
        camera,
        frames,
        depth,
        calibration,
        landmarks,
    )
    with atomic_path(folder / "contact_sheet.png") as path:
        write_image(path, sheet)
    lap("contact sheet")
    log.info(
        "%s: done in %.1f s (%s)",
        subject,
        sum(seconds.values()),
        ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items()),
    )
    return seconds
