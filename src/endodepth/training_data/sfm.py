"""Structure from motion of an undistorted video with COLMAP through pycolmap (paper, "Data
Preprocessing").

SIFT features inside the field-of-view mask (optionally on frames downscaled to
``max_image_size`` and contrast-normalised by CLAHE on the lightness channel), sequential
matching, then global (GLOMAP, the default) or incremental mapping (``mapper``) with one PINHOLE
camera fixed to the calibration (no refinement of focal length, principal point or extra
parameters). COLMAP puts pixel centres at +0.5, the library at 0 (OpenCV): the conversion happens
only here, in :func:`colmap_camera_params` and :func:`read_model`.

Monocular forward motion occasionally drifts in scale. A drifted model shows as a higher mean
reprojection error, shorter tracks or fewer registered frames, so each model is checked against
GT-free limits (:func:`quality_problems`) and mapping is retried with another seed, a bounded
number of times. Every model of every attempt is a candidate; the best by the checks
(:func:`preference`: passing first, then frames, track length, error) is kept, and when even that
one fails the checks the job stops or goes on with the problems in the quality table
(``on_quality_failure``).

Segments: texture-poor or fast passages split a video into several models. The other models of
the chosen model's attempt that register at least ``min_segment_frames`` frames are kept as
*SfM segments* (the authors trained on segments too). The chosen model is segment 0, in the
output folder itself; segment ``s`` is in ``segments/<s>/`` under it, numbered by first frame.
Each segment has its own world frame and scale; :func:`read_model` reads them all into one
:class:`SfmModel` whose ``segment`` array says which frame belongs to which.

Reproducibility (``deterministic``, the default): COLMAP gives the same model for the same frames
only on one thread. With more, feature extraction numbers the images in the order the threads
finish them, matching and two-view verification vary with the order in which the threads meet
the pairs (verification draws its RANSAC samples from per-thread generators), and mapping varies
even on an identical database (docs/training-data.md; ``bench/sfm_determinism.py`` compares the
modes). The deterministic mode imports the images in frame order before extraction (their ids
are then fixed and extraction gives the same features on any number of threads), runs matching
and mapping on one thread and seeds the verification RANSAC with ``seed``.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

# cv2 before pycolmap: with pycolmap loaded first, cv2.imwrite aborted. This is the one module
# that imports pycolmap, so every process that loads it has cv2 loaded first.
import cv2  # noqa: F401
import numpy as np
import pandas as pd
import pycolmap
from PIL import Image

from endodepth.geometry import make_pose
from endodepth.options import StageOptions
from endodepth.training_data.undistortion import frame_from_name

__all__ = [
    "COLMAP_PIXEL_OFFSET",
    "SfmError",
    "SfmModel",
    "SfmOptions",
    "QUALITY_FAILURE_ACTIONS",
    "check_chosen",
    "colmap_camera_params",
    "feature_mask",
    "feature_scale",
    "model_quality",
    "normalise_contrast",
    "preference",
    "quality_problems",
    "read_model",
    "reconstruct",
    "segment_rows",
]

log = logging.getLogger(__name__)

COLMAP_PIXEL_OFFSET = 0.5
"""COLMAP pixel = OpenCV pixel + 0.5 (COLMAP's top-left pixel centre is at (0.5, 0.5))."""


MAPPERS = ("incremental", "global")
"""``mapper``: COLMAP's incremental mapper, or the global one (GLOMAP: rotation averaging and
global positioning, then bundle adjustment)."""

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
    attempts: int = 3
    min_registered_fraction: float = 0.95
    max_reprojection_error_px: float = 1.0
    min_mean_track_length: float = 4.0
    max_step_ratio: float = 10.0
    fail_registered_fraction: float = 0.5
    on_quality_failure: str = "warn"
    min_segment_frames: int = 10

    def __post_init__(self) -> None:
        if self.mapper not in MAPPERS:
            raise ValueError(f"sfm.mapper is {self.mapper!r}; use one of {list(MAPPERS)}")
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

    valid = np.asarray(Image.open(mask_path).convert("L")) > 127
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
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = options.overlap
    pairing.quadratic_overlap = options.quadratic_overlap
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = options.seed
    pycolmap.match_sequential(
        database,
        matching_options=matching,
        pairing_options=pairing,
        verification_options=verification,
        device=pycolmap.Device.cpu,
    )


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


def _map(
    database: Path, image_folder: Path, work: Path, options: SfmOptions, seed: int, threads: int
):
    """The models of one mapping attempt: COLMAP's incremental mapper or GLOMAP's global one."""
    if options.mapper == "global":
        return pycolmap.global_mapping(
            database, image_folder, work, options=_global_mapping_options(options, seed, threads)
        )
    return pycolmap.incremental_mapping(
        database, image_folder, work, options=_mapping_options(options, seed, threads)
    )


def max_step_ratio(reconstruction: pycolmap.Reconstruction) -> float:
    """Longest camera step between consecutive registered frames over the median step.

    A mis-registered frame shows as a jump of the camera far beyond the smooth motion of a video.
    """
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
    """Reasons a model looks bad (empty when it passes the GT-free checks)."""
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
    if quality["max_step_ratio"] > options.max_step_ratio:
        problems.append(
            f"a camera jumps {quality['max_step_ratio']:.1f} times the median step "
            f"(> {options.max_step_ratio})"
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


def reconstruct(
    image_folder: str | Path,
    image_names: list[str],
    mask_path: str | Path,
    K: np.ndarray,
    output_folder: str | Path,
    options: SfmOptions = SfmOptions(),
    threads: int = 1,
    source: str = "video",
) -> pd.DataFrame:
    """Reconstruct the undistorted frames ``image_names`` of ``image_folder`` into a COLMAP model.

    ``K: (3, 3)`` is the fixed pinhole camera (OpenCV pixels) of the frames as they are,
    ``mask_path`` the field-of-view mask (255 = valid), eroded by ``mask_margin_px`` for the
    features (:func:`feature_mask`). Features are found on frames downscaled to
    ``max_image_size`` (COLMAP scales the keypoints back) after CLAHE when ``clahe_clip_limit``
    > 0. Every model of every attempt is a candidate; the best by :func:`preference` is written to
    ``output_folder`` (COLMAP binary format; written to a temporary sibling, then renamed).

    Returns the quality table, one row per model of each attempt (``attempt, seed, model,
    models``, the figures of :func:`model_quality`, ``problems``, the wall seconds
    ``extraction_s`` (contrast normalisation and features), ``matching_s``, ``features_s``
    (the two), ``mapping_s`` (this attempt), ``sfm_s`` (all), ``chosen``, ``segment``: the
    model's SfM segment, -1 when not kept; an attempt without a model has one row with
    ``model`` -1). The other models of the chosen model's attempt with at least
    ``min_segment_frames`` frames are written as segments (:func:`segment_rows`). Raises
    :class:`SfmError` naming ``source`` when the segments register fewer than
    ``fail_registered_fraction`` of the frames, or the chosen model fails the checks with
    ``on_quality_failure: stop``; with ``warn`` its problems are logged as a warning and stay
    in its row. ``threads`` is used by extraction, and by matching and mapping unless
    ``options.deterministic`` asks for one thread there.
    """
    output_folder = Path(output_folder)
    if output_folder.exists():
        raise FileExistsError(f"{output_folder} exists already; remove it to reconstruct again")
    output_folder.parent.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    best_row = -1
    attempts: list[dict[int, pycolmap.Reconstruction]] = []
    with tempfile.TemporaryDirectory(prefix="sfm-", dir=output_folder.parent) as work:
        database = Path(work) / "database.db"
        start = time.perf_counter()
        mask = Path(work) / "feature_mask.png"
        feature_mask(Path(mask_path), options.mask_margin_px, mask)
        feature_folder = Path(image_folder)
        if options.clahe_clip_limit > 0:
            feature_folder = Path(work) / "clahe"
            normalise_contrast(
                Path(image_folder), image_names, options.clahe_clip_limit, feature_folder, threads
            )
        _extract(database, feature_folder, image_names, mask, K, options, threads)
        extraction_s = time.perf_counter() - start
        if options.deterministic:
            threads = 1
        _match(database, options, threads)
        features_s = time.perf_counter() - start
        matching_s = features_s - extraction_s
        log.info("%s: features in %.1f s, matches in %.1f s", source, extraction_s, matching_s)
        for attempt in range(options.attempts):
            seed = options.seed + attempt
            start = time.perf_counter()
            models = _map(
                database, feature_folder, Path(work) / f"attempt{attempt}", options, seed, threads
            )
            mapping_s = time.perf_counter() - start
            attempts.append(models)
            candidates = sorted(models.items()) or [(-1, pycolmap.Reconstruction())]
            scale = feature_scale(
                *Image.open(feature_folder / image_names[0]).size, options.max_image_size
            )
            passed = False
            for index, model in candidates:
                quality = model_quality(model, len(image_names), scale)
                problems = "; ".join(quality_problems(quality, options))
                rows.append(
                    {"attempt": attempt, "seed": seed, "model": index, "models": len(models)}
                    | quality
                    | {"problems": problems, "extraction_s": extraction_s}
                    | {"matching_s": matching_s, "features_s": features_s, "mapping_s": mapping_s}
                )
                log.info(
                    "%s: attempt %d (seed %d) in %.1f s, model %d of %d: %s; %s",
                    source,
                    attempt,
                    seed,
                    mapping_s,
                    index,
                    len(models),
                    ", ".join(f"{k} {v:.3g}" for k, v in quality.items()),
                    problems or "accepted",
                )
                if index >= 0 and (
                    best_row < 0 or preference(rows[-1]) > preference(rows[best_row])
                ):
                    best_row = len(rows) - 1
                passed |= index >= 0 and not problems
            if passed:
                break
    table = pd.DataFrame(rows)
    table["sfm_s"] = features_s + table.groupby("attempt")["mapping_s"].first().sum()
    table["chosen"] = np.arange(len(table)) == best_row
    table["segment"] = segment_rows(table, options.min_segment_frames)
    check_chosen(table, best_row >= 0, options, source)
    partial = output_folder.with_name(output_folder.name + ".tmp")
    shutil.rmtree(partial, ignore_errors=True)
    for row in table[table["segment"] >= 0].itertuples():
        folder = partial / SEGMENTS_FOLDER / str(row.segment) if row.segment else partial
        folder.mkdir(parents=True)
        attempts[row.attempt][row.model].write(folder)
    partial.rename(output_folder)
    return table


def segment_rows(table: pd.DataFrame, min_frames: int) -> np.ndarray:
    """SfM segment of each row of a quality table (-1: not kept): the chosen model is 0, the
    other models of its attempt with at least ``min_frames`` registered frames follow in the
    order of their first frame."""
    segment = np.full(len(table), -1, dtype=np.int64)
    if not table["chosen"].any():
        return segment
    chosen = np.flatnonzero(table["chosen"])[0]
    others = np.flatnonzero(
        (table["attempt"] == table["attempt"].iloc[chosen])
        & (table["model"] >= 0)
        & (table["registered"] >= min_frames)
        & ~table["chosen"]
    )
    segment[chosen] = 0
    order = others[np.argsort(table["first_frame"].to_numpy()[others], kind="stable")]
    segment[order] = np.arange(1, len(order) + 1)
    return segment


def check_chosen(table: pd.DataFrame, found: bool, options: SfmOptions, source: str) -> None:
    """Stop (:class:`SfmError`) when the kept segments of a quality table hold fewer than
    ``fail_registered_fraction`` of the frames, or warn about (or stop at) the chosen model's
    problems; ``found``: whether any attempt gave a model."""
    frames = int(table["frames"].iloc[0])
    chosen = table[table["chosen"]].iloc[0] if found else None
    registered = int(table.loc[table["segment"] >= 0, "registered"].sum())
    if chosen is None or registered < options.fail_registered_fraction * frames:
        raise SfmError(
            f"{source}: SfM registered {registered} of {frames} frames in "
            f"{options.attempts} attempts, at least {options.fail_registered_fraction:.0%} are "
            "needed; the video may lack texture or overlap between frames (try "
            "sfm.clahe_clip_limit 2, a smaller sfm.peak_threshold, a larger sfm.overlap, or a "
            "denser frame step)"
        )
    if chosen["problems"]:
        segments = int((table["segment"] >= 0).sum())
        message = (
            f"{source}: the best of {len(table)} SfM models (attempt {chosen['attempt']}, model "
            f"{chosen['model']}) fails the quality checks: {chosen['problems']}; kept "
            f"{segments} SfM segment(s) with {registered} of {frames} frames"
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
