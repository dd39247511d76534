"""The frame checks of an SfM model: a frame that a check marks as wrong leaves the model.

COLMAP (or GLOMAP) registers a frame whenever it can, and occasionally registers one wrongly:
a frame whose pose rests on a handful of points, a frame whose points do not reproject, or a
run of frames that the mapper put somewhere else along the video (a camera that jumps). Such
frames would become sparse depth and flow with wrong poses, so they are taken out of the model
before the point filter and the sparse data ever see it (:func:`check_frames`):

- **too few inlier observations**: a frame observing fewer than ``min_frame_observations`` 3D
  points (COLMAP registers a frame from 30 inliers);
- **a high reprojection error**: a frame whose observations reproject with a mean error above
  ``max_frame_error_px`` (pixels of the image SIFT ran on);
- **a camera jump without shared points**: the camera moves more than ``max_step_ratio`` times
  the median step between consecutive registered frames, and the two frames observe fewer
  3D points in common than ``min_jump_shared_fraction`` of the points the one with fewer
  observes. Fast motion makes long steps too, but the frames on either side still see the
  same tissue and share its points (consecutive frames of a good model share two thirds or
  more), so a long step with shared points is motion, not a failure. A frame put somewhere
  else by the mapper shares few: the model is cut at such a jump.

The frames left form *pieces* (runs of frames between cuts); a piece with fewer than
``min_segment_frames`` frames is dropped as well. Each piece is a model of its own (:func:`piece`),
with the points that at least two of its frames observe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pycolmap

from endodepth.training_data.undistortion import frame_from_name

__all__ = ["FrameChecks", "check_frames", "dropped_summary", "piece"]


@dataclass(frozen=True)
class FrameChecks:
    """The verdicts of :func:`check_frames` on one model.

    Attributes:
        pieces: image ids of each piece (runs of checked frames between cuts, in frame order),
            longest first; pieces shorter than ``min_segment_frames`` are not here.
        frames: one row per registered frame, in frame order: ``frame, image_id,
            observations, error_px`` (mean reprojection error in feature pixels), ``step_ratio``
            (camera step from the previous frame left after the per-frame checks, over the
            median step; NaN for the first), ``shared_fraction`` (3D points that the frames
            before and after that step share, over the points the one with fewer observes; NaN
            where the step is not a jump), ``cut`` (why
            the model is cut before this frame, "" where it is not), ``piece`` (its index in
            ``pieces``, -1 when dropped) and ``reason`` (why it was dropped, "" when kept).
    """

    pieces: list[list[int]]
    frames: pd.DataFrame


def check_frames(
    reconstruction: pycolmap.Reconstruction,
    scale: float,
    min_frame_observations: int,
    max_frame_error_px: float,
    max_step_ratio: float,
    min_jump_shared_fraction: float,
    min_segment_frames: int,
) -> FrameChecks:
    """Check every registered frame of ``reconstruction`` (module docstring); ``scale`` is the
    frame pixels per feature pixel (:func:`endodepth.training_data.sfm.feature_scale`)."""
    table = _frame_table(reconstruction, scale)
    observations, error = table["observations"].to_numpy(), table["error_px"].to_numpy()
    reason = np.full(len(table), "", dtype=object)
    for row in np.flatnonzero(observations < min_frame_observations):
        reason[row] = f"{observations[row]} inlier observations (< {min_frame_observations})"
    for row in np.flatnonzero((reason == "") & (error > max_frame_error_px)):
        reason[row] = f"reprojection error {error[row]:.2f} px (> {max_frame_error_px})"
    left = np.flatnonzero(reason == "")
    step_ratio = np.full(len(table), np.nan)
    shared = np.full(len(table), np.nan)
    cut = np.full(len(table), "", dtype=object)
    runs: list[list[int]] = []
    if len(left):
        centres = table[["x", "y", "z"]].to_numpy()[left]
        steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
        median = max(float(np.median(steps)), 1e-12) if len(steps) else 1.0
        step_ratio[left[1:]] = steps / median
        ids = table["image_id"].to_numpy()
        runs = [[int(left[0])]]
        for k in range(1, len(left)):
            row = int(left[k])
            if step_ratio[row] > max_step_ratio:
                previous = int(left[k - 1])
                common = _shared_points(reconstruction, ids[previous], ids[row])
                shared[row] = common / max(1, min(observations[previous], observations[row]))
                if shared[row] < min_jump_shared_fraction:
                    cut[row] = (
                        f"the camera jumps {step_ratio[row]:.1f} times the median step "
                        f"(> {max_step_ratio}) and the frames on either side share {common} "
                        f"points, {shared[row]:.0%} of their points "
                        f"(< {min_jump_shared_fraction:.0%})"
                    )
                    runs.append([])
            runs[-1].append(row)
    kept = sorted((run for run in runs if len(run) >= min_segment_frames), key=len, reverse=True)
    piece = np.full(len(table), -1, dtype=np.int64)
    for index, run in enumerate(kept):
        piece[run] = index
    for run in runs:
        if len(run) < min_segment_frames:
            reason[run] = f"in a piece of {len(run)} frames between cuts (< {min_segment_frames})"
    frames = table.drop(columns=["x", "y", "z"]).assign(
        step_ratio=step_ratio, shared_fraction=shared, cut=cut, piece=piece, reason=reason
    )
    return FrameChecks(
        pieces=[[int(table["image_id"].iloc[row]) for row in run] for run in kept],
        frames=frames,
    )


def _frame_table(reconstruction: pycolmap.Reconstruction, scale: float) -> pd.DataFrame:
    """``frame, image_id, observations, error_px, x, y, z`` (camera centre) of every registered
    image, in frame order."""
    point_ids = np.fromiter(reconstruction.points3D.keys(), dtype=np.int64)
    xyz = np.array([p.xyz for p in reconstruction.points3D.values()], dtype=np.float64)
    order = np.argsort(point_ids)
    point_ids, xyz = point_ids[order], xyz.reshape(-1, 3)[order]
    rows = []
    for image_id in reconstruction.reg_image_ids():
        image = reconstruction.image(image_id)
        observed = image.get_observation_points2D()
        ids = np.array([p.point3D_id for p in observed], dtype=np.int64)
        uv = np.array([p.xy for p in observed], dtype=np.float64).reshape(-1, 2)
        rows.append(
            {
                "frame": frame_from_name(image.name),
                "image_id": int(image_id),
                "observations": len(ids),
                "error_px": _mean_error(image, xyz[np.searchsorted(point_ids, ids)], uv) / scale,
            }
            | dict(zip("xyz", image.projection_center(), strict=True))
        )
    columns = ["frame", "image_id", "observations", "error_px", "x", "y", "z"]
    return pd.DataFrame(rows, columns=columns).sort_values("frame", ignore_index=True)


def _mean_error(image: pycolmap.Image, points: np.ndarray, uv: np.ndarray) -> float:
    """Mean reprojection error (frame pixels) of ``points: (N, 3)`` observed at ``uv: (N, 2)``
    (COLMAP pixels) in ``image``; inf without observations."""
    if not len(points):
        return float("inf")
    pose = np.asarray(image.cam_from_world().matrix(), dtype=np.float64)
    camera = points @ pose[:, :3].T + pose[:, 3]
    K = np.asarray(image.camera.calibration_matrix(), dtype=np.float64)
    projected = camera @ K.T
    projected = projected[:, :2] / projected[:, 2:]
    return float(np.linalg.norm(projected - uv, axis=1).mean())


def _shared_points(reconstruction: pycolmap.Reconstruction, first: int, second: int) -> int:
    """3D points that both images (ids ``first``, ``second``) observe."""

    def seen(image_id: int) -> set[int]:
        image = reconstruction.image(int(image_id))
        return {p.point3D_id for p in image.get_observation_points2D()}

    return len(seen(first) & seen(second))


def piece(reconstruction: pycolmap.Reconstruction, image_ids: list[int]) -> pycolmap.Reconstruction:
    """A copy of ``reconstruction`` with only the frames of ``image_ids`` registered (the others
    deregistered, with the points that fewer than two of the kept frames observe)."""
    kept = set(image_ids)
    copy = pycolmap.Reconstruction(reconstruction)
    for image_id in list(copy.reg_image_ids()):
        if image_id not in kept:
            copy.deregister_frame(copy.image(image_id).frame_id)
    return copy


def dropped_summary(frames: pd.DataFrame) -> str:
    """The cuts and dropped frames of a :attr:`FrameChecks.frames` table and why, runs of
    consecutive frames with one reason in one entry (``"cut before 90: ...; 90-99: ...; 45:
    ..."``)."""
    entries = [
        f"cut before {row.frame}: {row.cut}" for row in frames[frames["cut"] != ""].itertuples()
    ]
    dropped = frames[frames["piece"] < 0]
    for reason, group in dropped.groupby("reason", sort=False):
        numbers = group["frame"].to_numpy()
        breaks = np.flatnonzero(np.diff(numbers) != 1) + 1
        for run in np.split(numbers, breaks):
            span = f"{run[0]}" if len(run) == 1 else f"{run[0]}-{run[-1]}"
            entries.append(f"{span}: {reason}")
    return "; ".join(entries)
