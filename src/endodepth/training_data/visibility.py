"""Smoothing of the SfM point visibility over registered frames (paper, "Data Preprocessing").

SfM marks a point visible only in the frames whose keypoints it was triangulated from
(``b_n^j = 1``, paper eq. 3). The camera moves continuously, so a point seen in registered frame
``j`` is counted as visible in the registered frames ``j - range .. j + range - 1`` (the authors'
code; ``range = 30`` in the paper). Frames are addressed by their position ``frame_pos`` in the
list of registered frames, not by their index in the video.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pandas as pd

from endodepth.options import StageOptions

__all__ = ["VisibilityOptions", "smooth_segment_visibility", "smooth_visibility"]


@dataclass(frozen=True)
class VisibilityOptions(StageOptions):
    """Options of :func:`smooth_visibility` (config section ``visibility``, see the schema)."""

    section: ClassVar[str] = "visibility"

    range: int = 30


def smooth_visibility(
    observations: pd.DataFrame, frames: int, options: VisibilityOptions
) -> pd.DataFrame:
    """Smoothed visibility of the observed ``(frame_pos, point)`` pairs in ``observations``.

    ``frames`` is the number of registered frames. Returns the table ``frame_pos, point,
    observed`` sorted by frame then point, one row per visible pair; ``observed`` is true where
    SfM itself saw the point. ``options.range = 0`` keeps SfM's visibility.
    """
    frame_pos = observations["frame_pos"].to_numpy(np.int64)
    point = observations["point"].to_numpy(np.int64)
    if len(frame_pos) and (frame_pos.min() < 0 or frame_pos.max() >= frames):
        raise ValueError(f"frame positions must lie in [0, {frames}), got {frame_pos.max()}")
    points, point_row = np.unique(point, return_inverse=True)
    seen = np.zeros((frames + 1, len(points)), dtype=np.int32)  # row 0: before the first frame
    seen[frame_pos + 1, point_row] = 1
    cumulative = np.cumsum(seen, axis=0)
    # seen in j -> visible in j - range .. j + range - 1, i.e. i visible if seen in
    # i - range + 1 .. i + range
    frame = np.arange(frames)
    high = np.minimum(frame + options.range, frames - 1) if options.range else frame
    low = np.maximum(frame - options.range + 1, 0) if options.range else frame
    visible = cumulative[high + 1] - cumulative[low] > 0
    smoothed_frame, smoothed_row = np.nonzero(visible)
    return pd.DataFrame(
        {
            "frame_pos": smoothed_frame.astype(np.int64),
            "point": points[smoothed_row],
            "observed": seen[smoothed_frame + 1, smoothed_row] > 0,
        }
    )


def smooth_segment_visibility(
    observations: pd.DataFrame, segment: np.ndarray, options: VisibilityOptions
) -> pd.DataFrame:
    """:func:`smooth_visibility` within each SfM segment: ``segment: (N,)`` is the segment of
    each of the N registered frames, and a point's visibility never spreads to the frames of
    another segment (whose poses are in another world frame)."""
    tables = []
    for s in np.unique(segment):
        frames = np.flatnonzero(segment == s)
        local = np.full(len(segment), -1, dtype=np.int64)
        local[frames] = np.arange(len(frames))
        part = observations[np.isin(observations["frame_pos"].to_numpy(), frames)]
        part = part.assign(frame_pos=local[part["frame_pos"].to_numpy()])
        smoothed = smooth_visibility(part, len(frames), options)
        tables.append(smoothed.assign(frame_pos=frames[smoothed["frame_pos"].to_numpy()]))
    return pd.concat(tables, ignore_index=True).sort_values(
        ["frame_pos", "point"], ignore_index=True
    )
