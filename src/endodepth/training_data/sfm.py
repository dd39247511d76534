"""Structure from motion of an undistorted video with COLMAP through pycolmap (paper, "Data
Preprocessing").

SIFT features inside the field-of-view mask (optionally on frames downscaled to
``max_image_size`` and contrast-normalised by CLAHE on the lightness channel), sequential
matching, then global (GLOMAP, the default) or incremental mapping (``mapper``) with one PINHOLE
camera fixed to the calibration (no refinement of focal length, principal point or extra
parameters). COLMAP puts pixel centres at +0.5, the library at 0 (OpenCV): the conversion happens
only here, in :func:`colmap_camera_params` and :func:`read_model`.

Three steps, three rules: :func:`extract_features` writes the SIFT features of the frames into
a COLMAP database (rule ``sfm_features``, on every thread), :func:`match_features` matches
them (rule ``sfm_matches``, on every thread), :func:`reconstruct` maps the matches and checks
the result (rule ``sfm``); :func:`reconstruct_frames` runs all three.

Checks that change what goes on: every frame of every model is checked
(:mod:`endodepth.training_data.sfm_checks`): a frame with too few inlier observations or a high
reprojection error leaves the model, and the model is cut where the camera jumps without the
frames on either side sharing their points; each piece of at least ``min_segment_frames``
frames is a candidate, and only checked frames are written. Each candidate is then checked
against GT-free limits (:func:`quality_problems`: registered fraction, reprojection error,
track length). While the best candidate fails them, mapping is retried with each of
``retries`` (another mapper or other mapping options on the same matches; a retry that would
repeat an earlier attempt is left out in the deterministic mode). The best candidate by
:func:`preference` is kept, and when even that one fails the checks the job stops or goes on
with the problems in the quality table (``on_quality_failure``).

Segments: texture-poor or fast passages split a video into several models, and a cut splits a
model. The other pieces of the chosen piece's attempt are kept as *SfM segments* (the authors
trained on segments too). The chosen piece is segment 0, in the output folder itself; segment
``s`` is in ``segments/<s>/`` under it, numbered by first frame. Each segment has its own world
frame and scale; :func:`read_model` reads them all into one :class:`SfmModel` whose ``segment``
array says which frame belongs to which.

Reproducibility (``deterministic``, the default): COLMAP gives the same model for the same frames
only on one thread. With more, feature extraction numbers the images in the order the threads
finish them, matching and two-view verification vary with the order in which the threads meet
the pairs (verification draws its RANSAC samples from per-thread generators), and mapping varies
even on an identical database (docs/training-data.md; ``bench/sfm_determinism.py`` compares the
modes). The deterministic mode imports the images in frame order before extraction (their ids
are then fixed and extraction gives the same features on any number of threads), matches fixed
runs of pairs in processes of one thread each (the same matches on any number of threads),
seeds the verification RANSAC with ``seed`` and maps on one thread.
"""

from __future__ import annotations

import logging
import multiprocessing
import re
import shutil
import sqlite3
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

# cv2 before pycolmap: with pycolmap loaded first, cv2.imwrite aborted. This is the one module
# that imports pycolmap, so every process that loads it has cv2 loaded first.
import cv2  # noqa: F401
import numpy as np
import pandas as pd
import pycolmap
from PIL import Image

from endodepth.atomic import write_error
from endodepth.geometry import make_pose
from endodepth.options import StageOptions
from endodepth.training_data.sfm_checks import check_frames, dropped_summary, piece
from endodepth.training_data.undistortion import frame_from_name, read_mask

__all__ = [
    "COLMAP_PIXEL_OFFSET",
    "SfmError",
    "SfmModel",
    "SfmOptions",
    "QUALITY_FAILURE_ACTIONS",
    "CAMERA_KEYS",
    "RETRY_KEYS",
    "attempt_plan",
    "camera_section",
    "check_chosen",
    "colmap_camera_params",
    "extract_features",
    "feature_mask",
    "match_features",
    "feature_scale",
    "model_quality",
    "normalise_contrast",
    "preference",
    "quality_problems",
    "read_model",
    "reconstruct",
    "reconstruct_frames",
    "segment_rows",
]

log = logging.getLogger(__name__)

COLMAP_PIXEL_OFFSET = 0.5
"""COLMAP pixel = OpenCV pixel + 0.5 (COLMAP's top-left pixel centre is at (0.5, 0.5))."""


MAPPERS = ("incremental", "global")
"""``mapper``: COLMAP's incremental mapper, or the global one (GLOMAP: rotation averaging and
global positioning, then bundle adjustment)."""

RETRY_KEYS = ("mapper", "tracks_per_view", "min_num_matches", "seed")
"""The options a retry (``sfm.retries``) may change: those of mapping, which runs again on the
same matches."""

CAMERA_KEYS = ("first_octave", "clahe_clip_limit", "max_image_size", "peak_threshold")
"""SfM options a camera sheet row may set for its videos (they depend on the camera)."""

QUALITY_FAILURE_ACTIONS = ("warn", "stop")
"""``on_quality_failure``: go on with the problems in the quality table, or stop the job."""


class SfmError(RuntimeError):
    """SfM could not reconstruct the video well enough."""


@dataclass(frozen=True)
class SfmOptions(StageOptions):
    """Options of :func:`reconstruct` (config section ``sfm``, see the schema)."""

    section: ClassVar[str] = "sfm"

    max_image_size: int = 720
    clahe_clip_limit: float = 2.0
    peak_threshold: float = 0.002
    max_num_features: int = 4096
    first_octave: int = -1
    overlap: int = 10
    quadratic_overlap: bool = True
    min_num_matches: int = 15
    mapper: str = "global"
    tracks_per_view: int | None = 150
    mask_margin_px: int = 5
    seed: int = 0
    deterministic: bool = True
    retries: tuple[dict, ...] = ({"mapper": "incremental"},)
    min_registered_fraction: float = 0.95
    max_reprojection_error_px: float = 1.0
    min_mean_track_length: float = 4.0
    min_frame_observations: int = 30
    max_frame_error_px: float = 2.0
    max_step_ratio: float = 10.0
    min_jump_shared_fraction: float = 0.25
    fail_registered_fraction: float = 0.5
    on_quality_failure: str = "warn"
    min_segment_frames: int = 10

    def __post_init__(self) -> None:
        if self.mapper not in MAPPERS:
            raise ValueError(f"sfm.mapper is {self.mapper!r}; use one of {list(MAPPERS)}")
        for retry in self.retries:
            unknown = sorted(set(retry) - set(RETRY_KEYS))
            if unknown:
                raise ValueError(
                    f"sfm.retries: {unknown} cannot change in a retry; a retry sets "
                    f"{list(RETRY_KEYS)}"
                )
            if retry.get("mapper", self.mapper) not in MAPPERS:
                raise ValueError(
                    f"sfm.retries: mapper {retry['mapper']!r}; use one of {list(MAPPERS)}"
                )
        if self.on_quality_failure not in QUALITY_FAILURE_ACTIONS:
            raise ValueError(
                f"sfm.on_quality_failure is {self.on_quality_failure!r}; use one of "
                f"{list(QUALITY_FAILURE_ACTIONS)}"
            )


@dataclass(frozen=True)
class SfmModel:
    """A COLMAP model (or the segments of one video) in the library's conventions, its images
    sorted by frame index.

    Attributes:
        frame_index: ``(N,)`` int64 video frame index of each registered image.
        segment: ``(N,)`` int64 SfM segment of each image (0: the chosen model). Poses and
            points of two segments are in different world frames and scales.
        image_names: the N image names.
        cam_from_world: ``(N, 4, 4)`` float64 world-to-camera poses.
        K: ``(3, 3)`` pinhole matrix, OpenCV pixels.
        width, height: image size.
        points: table ``point, x, y, z, track_length, error_px, segment`` (track_length:
            registered frames observing the point; segment: its SfM segment).
        observations: table ``frame_pos, point, u, v``: the SfM visibility, with the measured
            keypoint position in OpenCV pixels.
    """

    frame_index: np.ndarray
    image_names: list[str]
    cam_from_world: np.ndarray
    K: np.ndarray
    width: int
    height: int
    points: pd.DataFrame
    observations: pd.DataFrame
    segment: np.ndarray | None = None

    def __post_init__(self) -> None:
        """One segment (0) where ``segment`` or the points' ``segment`` column is not given."""
        if self.segment is None:
            object.__setattr__(self, "segment", np.zeros(len(self.frame_index), dtype=np.int64))
        if "segment" not in self.points:
            object.__setattr__(self, "points", self.points.assign(segment=0))


SEGMENTS_FOLDER = "segments"
"""Sub-folder of an SfM output folder holding the segments after the first (``segments/<s>/``)."""


def camera_section(section: dict, camera_row) -> dict:
    """Config section ``sfm`` for the videos of one camera: the row's (camera sheet) own values
    of :data:`CAMERA_KEYS` laid over ``section``; an absent or empty cell keeps the config's."""
    own = {key: camera_row[key] for key in CAMERA_KEYS if camera_row.get(key) is not None}
    return section | own


def colmap_camera_params(K: np.ndarray) -> list[float]:
    """COLMAP PINHOLE parameters ``fx, fy, cx, cy`` of an OpenCV ``K: (3, 3)``."""
    return [
        float(K[0, 0]),
        float(K[1, 1]),
        float(K[0, 2]) + COLMAP_PIXEL_OFFSET,
        float(K[1, 2]) + COLMAP_PIXEL_OFFSET,
    ]


def feature_mask(mask_path: Path, margin_px: int, output_path: Path) -> None:
    """Write the field-of-view mask of ``mask_path`` eroded by ``margin_px`` to ``output_path``.

    Keypoints then lie at least ``margin_px`` inside the mask and the image (where the view
    touches the image edge), so that reprojections of the points, off by their reprojection
    error (COLMAP keeps up to 4 px), stay inside both. scipy.ndimage is imported here, not with the module, because the
    stages after SfM read models with this module and would pay a quarter second for it.
    """
    from scipy.ndimage import binary_erosion

    valid = read_mask(mask_path)
    if margin_px > 0:
        disc = np.hypot(*np.mgrid[-margin_px : margin_px + 1, -margin_px : margin_px + 1])
        valid = binary_erosion(valid, structure=disc <= margin_px, border_value=0)
    Image.fromarray(valid.astype(np.uint8) * 255).save(output_path)


def normalise_contrast(
    image_folder: Path,
    image_names: list[str],
    clip_limit: float,
    output_folder: Path,
    threads: int = 1,
) -> None:
    """Write each frame with CLAHE applied to its lightness (CIE L*a*b* L) to ``output_folder``.

    OpenCV CLAHE with ``clip_limit`` on 8 x 8 tiles; colour (a*, b*) is kept. Low-contrast
    tissue gets SIFT features spread over the view instead of only at the few strong edges.
    Frames keep their names (a JPEG name is written as JPEG of quality 100). Frames are done on
    ``threads`` threads (OpenCV releases the GIL; each frame's result does not depend on it).
    """
    output_folder.mkdir(parents=True, exist_ok=True)

    def normalise(name: str) -> None:
        image = cv2.imread(str(image_folder / name), cv2.IMREAD_COLOR)
        if image is None:
            raise SfmError(f"{image_folder / name}: cannot be read as an image")
        lab = cv2.cvtColor(image, cv2.COLOR_BGR2LAB)
        clahe = cv2.createCLAHE(clipLimit=clip_limit, tileGridSize=(8, 8))
        lab[..., 0] = clahe.apply(lab[..., 0])
        if not cv2.imwrite(
            str(output_folder / name), cv2.cvtColor(lab, cv2.COLOR_LAB2BGR), _write_params(name)
        ):
            raise OSError(f"could not write {output_folder / name}")

    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        list(pool.map(normalise, image_names))


def _write_params(name: str) -> list[int]:
    """OpenCV write parameters of a contrast-normalised frame: JPEG at quality 100, PNG (lossless)
    with fast compression."""
    if Path(name).suffix.lower() in (".jpg", ".jpeg"):
        return [cv2.IMWRITE_JPEG_QUALITY, 100]
    return [cv2.IMWRITE_PNG_COMPRESSION, 1]


def _extract(
    database: Path,
    image_folder: Path,
    image_names: list[str],
    mask_path: Path,
    K: np.ndarray,
    options: SfmOptions,
    threads: int,
) -> None:
    """SIFT features of ``image_names`` into a new COLMAP ``database``, on ``threads`` threads.

    The images are imported first, in the order of ``image_names``, so that their ids do not
    depend on the order in which the extraction threads finish them: the features are then the
    same on any number of threads.
    """
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = ",".join(f"{p:.10g}" for p in colmap_camera_params(K))
    reader.camera_mask_path = str(mask_path)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.max_image_size = options.max_image_size
    extraction.sift.peak_threshold = options.peak_threshold
    extraction.sift.max_num_features = options.max_num_features
    extraction.sift.first_octave = options.first_octave
    pycolmap.Database.open(database).close()
    pycolmap.import_images(
        database,
        image_folder,
        camera_mode=pycolmap.CameraMode.SINGLE,
        image_names=image_names,
        options=reader,
    )
    pycolmap.extract_features(
        database,
        image_folder,
        image_names=image_names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )


def _match(database: Path, options: SfmOptions, threads: int) -> None:
    """Sequential matching with two-view verification of the images of ``database``.

    Deterministic mode: the sequential pairs are split into ``threads`` runs of consecutive
    pairs, each matched on one thread in a process of its own on a copy of the database, and
    the matches merged back. A pair's matches and verification do not depend on the process or
    on the other pairs it matched (COLMAP's one-thread matcher, RANSAC seeded per estimate), so
    the database is the one-thread one on any number of threads; COLMAP's own threads share
    the pairs out as they finish and change the matches from run to run. Otherwise COLMAP's
    matcher runs on ``threads`` threads.
    """
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = options.overlap
    pairing.quadratic_overlap = options.quadratic_overlap
    if not options.deterministic:
        pycolmap.match_sequential(
            database,
            matching_options=_matching_options(threads),
            pairing_options=pairing,
            verification_options=_verification_options(options),
            device=pycolmap.Device.cpu,
        )
        return
    with pycolmap.Database.open(database) as opened:
        names = {image.image_id: image.name for image in opened.read_all_images()}
        pairs = pycolmap.SequentialPairGenerator(pairing, opened).all_pairs()
    named = [(names[first], names[second]) for first, second in pairs]
    chunks = [list(chunk) for chunk in np.array_split(np.arange(len(named)), threads) if len(chunk)]
    if len(chunks) <= 1:
        _match_pairs(database, named, options)
        return
    parts = [database.with_name(f"{database.stem}.part{k}.db") for k in range(len(chunks))]
    for part in parts:
        shutil.copyfile(database, part)
    with ProcessPoolExecutor(len(chunks), mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = [
            pool.submit(_match_pairs, part, [named[i] for i in chunk], options)
            for part, chunk in zip(parts, chunks, strict=True)
        ]
        for job in jobs:
            job.result()
    merged = sqlite3.connect(database)
    try:
        for part in parts:
            merged.execute("ATTACH DATABASE ? AS part", (str(part),))
            for table in ("matches", "two_view_geometries"):
                merged.execute(f"INSERT INTO main.{table} SELECT * FROM part.{table}")
            merged.commit()
            merged.execute("DETACH DATABASE part")
    finally:
        merged.close()  # before the database is renamed: nothing left in a journal
    for part in parts:
        part.unlink()


def _match_pairs(database: Path, pairs: list[tuple[str, str]], options: SfmOptions) -> None:
    """Match and verify the image ``pairs`` (names) of ``database`` on one thread."""
    pair_list = database.with_name(database.name + ".pairs.txt")
    pair_list.write_text("".join(f"{first} {second}\n" for first, second in pairs))
    imported = pycolmap.ImportedPairingOptions()
    imported.match_list_path = str(pair_list)
    pycolmap.match_image_pairs(
        database,
        matching_options=_matching_options(1),
        pairing_options=imported,
        verification_options=_verification_options(options),
        device=pycolmap.Device.cpu,
    )
    pair_list.unlink()


def _matching_options(threads: int) -> pycolmap.FeatureMatchingOptions:
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    return matching


def _verification_options(options: SfmOptions) -> pycolmap.TwoViewGeometryOptions:
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = options.seed
    return verification


def _mapping_options(options: SfmOptions, seed: int, threads: int):
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = threads
    mapping.random_seed = seed
    mapping.min_num_matches = options.min_num_matches
    mapping.ba_refine_focal_length = False
    mapping.ba_refine_principal_point = False
    mapping.ba_refine_extra_params = False
    mapping.mapper.abs_pose_refine_focal_length = False
    mapping.mapper.abs_pose_refine_extra_params = False
    mapping.extract_colors = False
    return mapping


def _global_mapping_options(options: SfmOptions, seed: int, threads: int):
    mapping = pycolmap.GlobalPipelineOptions()
    mapping.num_threads = threads
    mapping.random_seed = seed
    mapping.min_num_matches = options.min_num_matches
    mapper = mapping.mapper
    mapper.num_threads = threads
    mapper.random_seed = seed
    for stage in (mapper.rotation_averaging, mapper.global_positioning, mapper.retriangulation):
        stage.random_seed = seed
    mapper.global_positioning.use_gpu = False
    if options.tracks_per_view is not None:
        mapper.track_required_tracks_per_view = options.tracks_per_view
    mapper.bundle_adjustment.refine_focal_length = False
    mapper.bundle_adjustment.refine_principal_point = False
    mapper.bundle_adjustment.refine_extra_params = False
    return mapping


def _map(database: Path, image_folder: Path, work: Path, options: SfmOptions, threads: int):
    """The models of one mapping attempt: COLMAP's incremental mapper or GLOMAP's global one."""
    work.mkdir(parents=True, exist_ok=True)
    if options.mapper == "global":
        mapping = _global_mapping_options(options, options.seed, threads)
        return pycolmap.global_mapping(database, image_folder, work, options=mapping)
    mapping = _mapping_options(options, options.seed, threads)
    return pycolmap.incremental_mapping(database, image_folder, work, options=mapping)


def max_step_ratio(reconstruction: pycolmap.Reconstruction) -> float:
    """Longest camera step between consecutive registered frames over the median step."""
    images = sorted(
        (reconstruction.image(i) for i in reconstruction.reg_image_ids()),
        key=lambda image: frame_from_name(image.name),
    )
    if len(images) < 3:
        return 0.0
    centres = np.array([image.projection_center() for image in images])
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    return float(steps.max() / max(np.median(steps), 1e-12))


def feature_scale(width: int, height: int, max_image_size: int) -> float:
    """Frame pixels per pixel of the image SIFT ran on (1 unless downscaled to
    ``max_image_size``)."""
    return max(1.0, max(width, height) / max_image_size)


def model_quality(reconstruction: pycolmap.Reconstruction, frames: int, scale: float = 1.0) -> dict:
    """GT-free quality figures of a model of a video with ``frames`` frames; ``scale`` is
    :func:`feature_scale`, the mean reprojection error is also given in feature pixels."""
    registered = reconstruction.num_reg_images()
    points = reconstruction.num_points3D()
    error = reconstruction.compute_mean_reprojection_error() if points else float("inf")
    indices = [
        frame_from_name(reconstruction.image(i).name) for i in reconstruction.reg_image_ids()
    ]
    return {
        "frames": frames,
        "registered": registered,
        "first_frame": min(indices, default=-1),
        "last_frame": max(indices, default=-1),
        "registered_fraction": registered / max(frames, 1),
        "points": points,
        "mean_track_length": reconstruction.compute_mean_track_length() if points else 0.0,
        "mean_reprojection_error_px": error,
        "feature_scale": scale,
        "mean_reprojection_error_feature_px": error / scale,
        "max_step_ratio": max_step_ratio(reconstruction),
    }


def quality_problems(quality: dict, options: SfmOptions) -> list[str]:
    """Reasons a checked model looks bad (empty when it passes the GT-free checks). Camera jumps
    are not among them: :func:`endodepth.training_data.sfm_checks.check_frames` cuts the model
    at every jump that is not motion."""
    problems = []
    if quality["registered_fraction"] < options.min_registered_fraction:
        problems.append(
            f"registered {quality['registered']}/{quality['frames']} frames "
            f"(< {options.min_registered_fraction:.0%})"
        )
    if quality["mean_reprojection_error_feature_px"] > options.max_reprojection_error_px:
        problems.append(
            f"mean reprojection error {quality['mean_reprojection_error_feature_px']:.2f} px "
            f"of the feature image (> {options.max_reprojection_error_px})"
        )
    if quality["mean_track_length"] < options.min_mean_track_length:
        problems.append(
            f"mean track length {quality['mean_track_length']:.2f} "
            f"(< {options.min_mean_track_length})"
        )
    return problems


def preference(quality: dict) -> tuple:
    """Order of preference of candidate models: passing the checks, more frames, then longer
    tracks, then lower error."""
    return (
        quality["problems"] == "",
        quality["registered"],
        round(quality["mean_track_length"], 1),
        -quality["mean_reprojection_error_px"],
    )


def attempt_plan(options: SfmOptions) -> list[SfmOptions]:
    """The mapping attempts, in order: ``options`` itself, then each of ``options.retries`` laid
    over it. In the deterministic mode an attempt that would repeat an earlier one (the same
    mapping options) is left out, since it would give the same model."""
    plan = [options]
    for retry in options.retries:
        attempt = replace(options, **retry)
        if not (
            options.deterministic and any(_mapping_key(attempt) == _mapping_key(p) for p in plan)
        ):
            plan.append(attempt)
    return plan


def _mapping_key(options: SfmOptions) -> tuple:
    return tuple(getattr(options, key) for key in RETRY_KEYS)


def extract_features(
    image_folder: str | Path,
    image_names: list[str],
    mask_path: str | Path,
    K: np.ndarray,
    database: str | Path,
    options: SfmOptions = SfmOptions(),
    threads: int = 1,
) -> None:
    """SIFT features of the undistorted frames ``image_names`` of ``image_folder`` into a new
    COLMAP database ``database`` (rule ``sfm_features``).

    ``K: (3, 3)`` is the fixed pinhole camera (OpenCV pixels) of the frames as they are,
    ``mask_path`` the field-of-view mask (255 = valid), eroded by ``mask_margin_px`` for the
    features (:func:`feature_mask`). Features are found on frames downscaled to
    ``max_image_size`` (COLMAP scales the keypoints back) after CLAHE when ``clahe_clip_limit``
    > 0, on ``threads`` threads: the images are imported in frame order first, so the features
    are the same on any number of threads. Written in a work folder beside ``database`` and
    renamed when complete.
    """
    with _new_database(database) as work:
        mask = work / "feature_mask.png"
        feature_mask(Path(mask_path), options.mask_margin_px, mask)
        feature_folder = Path(image_folder)
        if options.clahe_clip_limit > 0:
            feature_folder = work / "clahe"
            normalise_contrast(
                Path(image_folder), image_names, options.clahe_clip_limit, feature_folder, threads
            )
        log.info(
            "SIFT on %d frames, %d threads: first_octave %d, max_image_size %d, CLAHE clip limit "
            "%g, peak_threshold %g, max_num_features %d",
            len(image_names),
            threads,
            options.first_octave,
            options.max_image_size,
            options.clahe_clip_limit,
            options.peak_threshold,
            options.max_num_features,
        )
        start = time.perf_counter()
        _extract(work / "database.db", feature_folder, image_names, mask, K, options, threads)
        seconds = time.perf_counter() - start
        log.info("features in %.1f s (%.2f frames/s)", seconds, len(image_names) / seconds)


def match_features(
    features: str | Path, database: str | Path, options: SfmOptions = SfmOptions(), threads: int = 1
) -> None:
    """Sequential matching with two-view verification of the features database ``features``
    (:func:`extract_features`) into a new database ``database`` (rule ``sfm_matches``): a
    copy, matched in a work folder beside it and renamed when complete. In the deterministic
    mode the matches are the same on any number of ``threads`` (:func:`_match`)."""
    with _new_database(database) as work:
        shutil.copyfile(features, work / "database.db")
        start = time.perf_counter()
        _match(work / "database.db", options, threads)
        log.info("matches in %.1f s on %d thread(s)", time.perf_counter() - start, threads)


@contextmanager
def _new_database(database: str | Path) -> Iterator[Path]:
    """A work folder ``<database>.work`` for the block to write ``database.db`` in, renamed to
    ``database`` when the block ends without an error; the folder is removed either way."""
    database = Path(database)
    if database.exists():
        raise FileExistsError(f"{database} exists already; remove it to write it again")
    work = database.with_name(database.name + ".work")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        with _write_errors_named(database):
            yield work
            (work / "database.db").rename(database)
    finally:
        shutil.rmtree(work, ignore_errors=True)


@contextmanager
def _write_errors_named(path: Path) -> Iterator[None]:
    """Raise the write errors of the block that name no file as an ``OSError`` naming ``path``
    and the likely cause: on a full disk COLMAP says "No registered database factory
    succeeded." (its SQLite errors) and the system "File too large" or "No space left"."""
    try:
        yield
    except RuntimeError as error:
        if not re.search(r"database|sqlite|write", str(error), re.IGNORECASE):
            raise
        raise OSError(
            f"COLMAP could not write {path}: {error} (disk full or not writable?)"
        ) from error
    except OSError as error:
        if error.filename is not None:
            raise
        raise write_error(error, path, path) from error


def reconstruct(
    database: str | Path,
    image_folder: str | Path,
    image_names: list[str],
    output_folder: str | Path,
    options: SfmOptions = SfmOptions(),
    threads: int = 1,
    source: str = "video",
) -> pd.DataFrame:
    """Map the matched features of ``database`` (:func:`match_features`; a copy is mapped),
    check every model's frames and write the checked model (rule ``sfm``).

    The attempts of :func:`attempt_plan` map one after the other until one gives a model that
    passes the checks. Each model's frames are checked (``sfm_checks.check_frames``): frames
    that fail leave it, it is cut at camera jumps that are not motion, and each piece of at
    least ``min_segment_frames`` frames is a candidate. The best candidate by
    :func:`preference` is written to ``output_folder`` (COLMAP binary format, in a temporary
    sibling renamed when complete) with the other pieces of its attempt as SfM segments
    (:func:`segment_rows`); only checked frames are in them.

    Returns the quality table, one row per piece of each model of each attempt (``attempt,
    mapper, seed, model, models, piece``; a model with no piece left has one row with ``piece``
    -1), the figures of :func:`model_quality` of the piece, ``model_registered`` (the frames
    the mapper registered in the model), ``dropped_frames`` and ``dropped`` (the model's frames
    that the checks took out and why, on each of its rows), ``problems``, the wall seconds
    ``mapping_s`` (this attempt) and ``sfm_s`` (all attempts), ``chosen`` and ``segment`` (-1
    when not kept). Raises :class:`SfmError` naming ``source`` when the segments hold fewer
    than ``fail_registered_fraction`` of the frames, or the chosen piece fails the checks with
    ``on_quality_failure: stop``. ``threads`` is used by mapping unless
    ``options.deterministic`` asks for one thread there.
    """
    output_folder = Path(output_folder)
    if output_folder.exists():
        raise FileExistsError(f"{output_folder} exists already; remove it to reconstruct again")
    output_folder.parent.mkdir(parents=True, exist_ok=True)
    work = output_folder.with_name(output_folder.name + ".work")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        with _write_errors_named(work):
            rows, pieces = _map_and_check(
                Path(database), Path(image_folder), image_names, work, options, threads, source
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    table = pd.DataFrame(rows)
    candidates = table["piece"] >= 0
    best = max(np.flatnonzero(candidates), key=lambda row: preference(rows[row]), default=-1)
    table["sfm_s"] = table.groupby("attempt")["mapping_s"].first().sum()
    table["chosen"] = np.arange(len(table)) == best
    table["segment"] = segment_rows(table, options.min_segment_frames)
    check_chosen(table, best >= 0, options, source)
    partial = output_folder.with_name(output_folder.name + ".tmp")
    shutil.rmtree(partial, ignore_errors=True)
    try:
        with _write_errors_named(output_folder):
            for row in table[table["segment"] >= 0].itertuples():
                folder = partial / SEGMENTS_FOLDER / str(row.segment) if row.segment else partial
                folder.mkdir(parents=True)
                pieces[row.Index].write(folder)
            partial.rename(output_folder)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return table


def reconstruct_frames(
    image_folder: str | Path,
    image_names: list[str],
    mask_path: str | Path,
    K: np.ndarray,
    output_folder: str | Path,
    options: SfmOptions = SfmOptions(),
    threads: int = 1,
    source: str = "video",
) -> pd.DataFrame:
    """:func:`extract_features`, :func:`match_features` and :func:`reconstruct` in one call, as
    the three rules run them (features and matches on ``threads`` threads); the quality table
    gains ``extraction_s`` and ``matching_s``."""
    output_folder = Path(output_folder)
    features = output_folder.with_name(output_folder.name + ".features.db")
    matches = output_folder.with_name(output_folder.name + ".matches.db")
    try:
        start = time.perf_counter()
        extract_features(image_folder, image_names, mask_path, K, features, options, threads)
        extraction_s = time.perf_counter() - start
        match_features(features, matches, options, threads)
        matching_s = time.perf_counter() - start - extraction_s
        table = reconstruct(
            matches, image_folder, image_names, output_folder, options, threads, source
        )
    finally:
        features.unlink(missing_ok=True)
        matches.unlink(missing_ok=True)
    return table.assign(extraction_s=extraction_s, matching_s=matching_s)


def _map_and_check(
    database: Path,
    image_folder: Path,
    image_names: list[str],
    work: Path,
    options: SfmOptions,
    threads: int,
    source: str,
) -> tuple[list[dict], dict[int, pycolmap.Reconstruction]]:
    """The quality rows of every attempt and the checked piece of each row."""
    copy = work / "database.db"
    shutil.copyfile(database, copy)
    if options.deterministic:
        threads = 1  # mapping varies from run to run on more
    scale = feature_scale(*Image.open(image_folder / image_names[0]).size, options.max_image_size)
    rows: list[dict] = []
    pieces: dict[int, pycolmap.Reconstruction] = {}
    previous = None
    for attempt, attempt_options in enumerate(attempt_plan(options)):
        start = time.perf_counter()
        models = _map(copy, image_folder, work / f"attempt{attempt}", attempt_options, threads)
        mapping_s = time.perf_counter() - start
        head = {"attempt": attempt, "mapper": attempt_options.mapper, "seed": attempt_options.seed}
        head |= {"models": len(models), "mapping_s": mapping_s}
        passed = False
        for index, model in sorted(models.items()) or [(-1, pycolmap.Reconstruction())]:
            model_rows = _check_model(model, len(image_names), scale, options)
            for row, checked in model_rows:
                row = head | {"model": index} | row
                log.info(
                    "%s: attempt %d (%s, seed %d) in %.1f s, model %d of %d, piece %d: %s; %s",
                    source,
                    attempt,
                    head["mapper"],
                    head["seed"],
                    mapping_s,
                    index,
                    len(models),
                    row["piece"],
                    ", ".join(f"{k} {row[k]:.3g}" for k in QUALITY_LOGGED),
                    row["problems"] or "accepted",
                )
                if checked is not None:
                    pieces[len(rows)] = checked
                    passed |= not row["problems"]
                rows.append(row)
            if model_rows[0][0]["dropped"]:
                log.info(
                    "%s: frames taken out of model %d: %s",
                    source,
                    index,
                    model_rows[0][0]["dropped"],
                )
        fingerprint = _fingerprint(models)
        if passed:
            break
        if fingerprint == previous:
            log.info(
                "%s: attempt %d reproduced the model of the attempt before it", source, attempt
            )
        previous = fingerprint
    return rows, pieces


QUALITY_LOGGED = ("registered", "points", "mean_track_length", "mean_reprojection_error_px")


def _check_model(
    model: pycolmap.Reconstruction, frames: int, scale: float, options: SfmOptions
) -> list[tuple[dict, pycolmap.Reconstruction | None]]:
    """The rows of one mapper model: one per checked piece, or one row without a piece."""
    if model.num_reg_images() == 0:
        row = model_quality(model, frames, scale) | {"piece": -1, "model_registered": 0}
        row |= {"dropped_frames": 0, "dropped": "", "problems": "no model"}
        return [(row, None)]
    checks = check_frames(
        model,
        scale,
        options.min_frame_observations,
        options.max_frame_error_px,
        options.max_step_ratio,
        options.min_jump_shared_fraction,
        options.min_segment_frames,
    )
    summary = {
        "model_registered": model.num_reg_images(),
        "dropped_frames": int((checks.frames["piece"] < 0).sum()),
        "dropped": dropped_summary(checks.frames),
    }
    if not checks.pieces:
        row = model_quality(model, frames, scale) | {"piece": -1} | summary
        row["problems"] = (
            f"no piece of at least {options.min_segment_frames} frames passes the frame checks"
        )
        return [(row, None)]
    result = []
    for index, image_ids in enumerate(checks.pieces):
        checked = piece(model, image_ids)
        row = model_quality(checked, frames, scale) | {"piece": index} | summary
        row["problems"] = "; ".join(quality_problems(row, options))
        result.append((row, checked))
    return result


def _fingerprint(models: dict[int, pycolmap.Reconstruction]) -> tuple:
    """What tells two attempts' models apart: each model's registered frames and points."""
    return tuple(
        (sorted(model.image(i).name for i in model.reg_image_ids()), model.num_points3D())
        for _, model in sorted(models.items())
    )


def segment_rows(table: pd.DataFrame, min_frames: int) -> np.ndarray:
    """SfM segment of each row of a quality table (-1: not kept): the chosen piece is 0, the
    other pieces of its attempt with at least ``min_frames`` registered frames follow in the
    order of their first frame."""
    segment = np.full(len(table), -1, dtype=np.int64)
    if not table["chosen"].any():
        return segment
    chosen = np.flatnonzero(table["chosen"])[0]
    others = np.flatnonzero(
        (table["attempt"] == table["attempt"].iloc[chosen])
        & (table["piece"] >= 0)
        & (table["registered"] >= min_frames)
        & ~table["chosen"]
    )
    segment[chosen] = 0
    order = others[np.argsort(table["first_frame"].to_numpy()[others], kind="stable")]
    segment[order] = np.arange(1, len(order) + 1)
    return segment


def check_chosen(table: pd.DataFrame, found: bool, options: SfmOptions, source: str) -> None:
    """Stop (:class:`SfmError`) when the kept segments of a quality table hold fewer than
    ``fail_registered_fraction`` of the frames, or warn about (or stop at) the chosen piece's
    problems; ``found``: whether any attempt gave a checked piece."""
    frames = int(table["frames"].iloc[0])
    chosen = table[table["chosen"]].iloc[0] if found else None
    registered = int(table.loc[table["segment"] >= 0, "registered"].sum())
    attempts = table["attempt"].nunique()
    if chosen is None or registered < options.fail_registered_fraction * frames:
        raise SfmError(
            f"{source}: SfM registered {registered} of {frames} frames that pass the checks in "
            f"{attempts} attempt(s), at least {options.fail_registered_fraction:.0%} are "
            "needed; the video may lack texture or overlap between frames (try "
            "sfm.clahe_clip_limit 2, a smaller sfm.peak_threshold, sfm.first_octave -1 for the "
            "camera, a larger sfm.overlap, or a denser frame step)"
        )
    if chosen["problems"]:
        segments = int((table["segment"] >= 0).sum())
        message = (
            f"{source}: the best of {len(table)} checked SfM models (attempt "
            f"{chosen['attempt']}, model {chosen['model']}, piece {chosen['piece']}) fails the "
            f"quality checks: {chosen['problems']}; kept {segments} SfM segment(s) with "
            f"{registered} of {frames} frames"
        )
        if options.on_quality_failure == "stop":
            raise SfmError(
                f"{message}; set sfm.on_quality_failure to warn to go on with this model"
            )
        log.warning("%s; going on with it (sfm.on_quality_failure: warn)", message)


def read_model(folder: str | Path) -> SfmModel:
    """Read an SfM output folder written by :func:`reconstruct` into library conventions: the
    model in ``folder`` and its segments in ``segments/<s>/`` as one :class:`SfmModel`.

    Frames are sorted by frame index over all segments, point ids of segment ``s`` are offset
    past those of the segments before it, so that ``point`` stays a key of the whole video.
    Image names must be ``<frame index>.png``; keypoints are shifted by -0.5 px to OpenCV pixels.
    """
    folder = Path(folder)
    segments = sorted((folder / SEGMENTS_FOLDER).glob("*"), key=lambda path: int(path.name))
    parts = [_read_one_model(folder)] + [_read_one_model(path) for path in segments]
    if len(parts) == 1:
        return parts[0]
    return _join_segments(parts, folder)


def _join_segments(parts: list[SfmModel], folder: Path) -> SfmModel:
    """One :class:`SfmModel` of the segments ``parts`` (segment ``s`` = ``parts[s]``)."""
    if len({(p.width, p.height, tuple(p.K.ravel())) for p in parts}) != 1:
        raise ValueError(f"{folder}: the SfM segments have different cameras")
    frame_index = np.concatenate([p.frame_index for p in parts])
    if len(np.unique(frame_index)) != len(frame_index):
        raise ValueError(f"{folder}: a frame is registered in two SfM segments")
    order = np.argsort(frame_index, kind="stable")
    position = np.empty(len(order), dtype=np.int64)
    position[order] = np.arange(len(order))
    first_pos = np.cumsum([0] + [len(p.frame_index) for p in parts])
    point_offset = np.cumsum(
        [0] + [int(p.points["point"].to_numpy().max(initial=-1)) + 1 for p in parts]
    )
    points, observations = [], []
    for s, part in enumerate(parts):
        points.append(part.points.assign(point=part.points["point"] + point_offset[s], segment=s))
        observations.append(
            part.observations.assign(
                frame_pos=position[part.observations["frame_pos"].to_numpy() + first_pos[s]],
                point=part.observations["point"] + point_offset[s],
            )
        )
    names = [name for p in parts for name in p.image_names]
    return SfmModel(
        frame_index=frame_index[order],
        image_names=[names[i] for i in order],
        cam_from_world=np.concatenate([p.cam_from_world for p in parts])[order],
        K=parts[0].K,
        width=parts[0].width,
        height=parts[0].height,
        points=pd.concat(points, ignore_index=True),
        observations=pd.concat(observations, ignore_index=True).sort_values(
            ["frame_pos", "point"], ignore_index=True
        ),
        segment=np.repeat(np.arange(len(parts)), np.diff(first_pos))[order],
    )


def _read_one_model(folder: Path) -> SfmModel:
    """One COLMAP model folder (without its segments)."""
    if not (folder / "cameras.bin").is_file() and not (folder / "cameras.txt").is_file():
        raise FileNotFoundError(f"{folder} holds no COLMAP model; rerun the sfm stage")
    reconstruction = pycolmap.Reconstruction(folder)
    cameras = list(reconstruction.cameras.values())
    if len(cameras) != 1 or cameras[0].model.name != "PINHOLE":
        raise ValueError(f"{folder}: expected one PINHOLE camera, got {len(cameras)} cameras")
    camera = cameras[0]
    fx, fy, cx, cy = camera.params
    K = np.array(
        [
            [fx, 0.0, cx - COLMAP_PIXEL_OFFSET],
            [0.0, fy, cy - COLMAP_PIXEL_OFFSET],
            [0.0, 0.0, 1.0],
        ]
    )
    images = sorted(
        (reconstruction.image(i) for i in reconstruction.reg_image_ids()),
        key=lambda image: frame_from_name(image.name),
    )
    cam_from_world = np.stack(
        [make_pose(*_rotation_translation(image.cam_from_world())) for image in images]
    )
    frame_pos, point, uv = [], [], []
    for j, image in enumerate(images):
        observed = image.get_observation_points2D()
        frame_pos.append(np.full(len(observed), j, dtype=np.int64))
        point.append(np.array([p.point3D_id for p in observed], dtype=np.int64))
        uv.append(np.array([p.xy for p in observed], dtype=np.float64).reshape(-1, 2))
    uv_all = np.concatenate(uv) - COLMAP_PIXEL_OFFSET
    observations = (
        pd.DataFrame(
            {
                "frame_pos": np.concatenate(frame_pos),
                "point": np.concatenate(point),
                "u": uv_all[:, 0],
                "v": uv_all[:, 1],
            }
        )
        .drop_duplicates(["frame_pos", "point"])
        .sort_values(["frame_pos", "point"], ignore_index=True)
    )
    point_ids = np.fromiter(reconstruction.points3D.keys(), dtype=np.int64)
    values = list(reconstruction.points3D.values())
    xyz = np.array([p.xyz for p in values], dtype=np.float64).reshape(-1, 3)
    track = observations.groupby("point").size().reindex(point_ids, fill_value=0)
    points = pd.DataFrame(
        {
            "point": point_ids,
            "x": xyz[:, 0],
            "y": xyz[:, 1],
            "z": xyz[:, 2],
            "track_length": track.to_numpy(np.int64),
            "error_px": np.array([p.error for p in values], dtype=np.float64),
        }
    )
    return SfmModel(
        frame_index=np.array([frame_from_name(image.name) for image in images], dtype=np.int64),
        image_names=[image.name for image in images],
        cam_from_world=cam_from_world,
        K=K,
        width=int(camera.width),
        height=int(camera.height),
        points=points.sort_values("point", ignore_index=True),
        observations=observations,
    )


def _rotation_translation(rigid: pycolmap.Rigid3d) -> tuple[np.ndarray, np.ndarray]:
    matrix = np.asarray(rigid.matrix(), dtype=np.float64)
    return matrix[:, :3], matrix[:, 3]
