"""A figure of one video's SfM for a person to look at: camera path, sparse cloud, sparse depth.

Top row: the sparse cloud (grey) and the camera path (coloured by frame, start marked) seen along
the cloud's principal axes (a top view: axes 1-2; a side view: axes 1-3), of the chosen model
(SfM segment 0; the other segments have their own world frames). Bottom row: a few
registered frames spread over the video with the SfM points they observe, coloured by z-depth
(blue near, red far; one colour scale per frame). The title gives the figures of the chosen row
of ``sfm_quality.tsv``, the frames that the frame checks took out of the model and why, and, in
red, its problems (the warning of ``on_quality_failure: warn``).
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from endodepth.geometry import invert, transform  # noqa: E402
from endodepth.training_data.sfm import SfmModel  # noqa: E402

__all__ = ["sfm_figure"]


def _principal_axes(points: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rows: the principal directions of ``points: (N, 3)``, largest spread first."""
    centred = points - points.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2]


def sfm_figure(
    model: SfmModel,
    read_image: Callable[[str], np.ndarray],
    chosen: pd.Series,
    path: Path,
    title: str,
    frames: int = 4,
) -> None:
    """Write the figure (PNG) of ``model`` to ``path``.

    ``read_image(name)`` returns the undistorted frame ``(H, W, 3)`` uint8 RGB of an image name;
    ``chosen`` is the chosen row of the quality table (``sfm_quality.tsv``).
    """
    xyz = model.points[["x", "y", "z"]].to_numpy(np.float64)
    first = model.segment == 0
    centres = invert(model.cam_from_world[first])[:, :3, 3]
    cloud_0 = xyz[model.points["segment"].to_numpy() == 0]
    low, high = np.percentile(cloud_0, [1, 99], axis=0) if len(cloud_0) else (0, 0)
    shown = cloud_0[np.all((cloud_0 >= low) & (cloud_0 <= high), axis=1)]
    axes3 = _principal_axes(np.vstack([shown, centres]))
    figure = plt.figure(figsize=(4 * frames, 8.5), layout="constrained")
    grid = figure.add_gridspec(2, frames)
    for column, (a, b, name) in enumerate([(0, 1, "top view"), (0, 2, "side view")]):
        plot = figure.add_subplot(grid[0, 2 * column : 2 * column + 2])
        cloud, path_2d = shown @ axes3.T, centres @ axes3.T
        plot.scatter(cloud[:, a], cloud[:, b], s=1, c="0.6", linewidths=0)
        plot.plot(path_2d[:, a], path_2d[:, b], "-", c="k", lw=0.8)
        dots = plot.scatter(
            path_2d[:, a], path_2d[:, b], s=10, c=model.frame_index[first], cmap="viridis", zorder=3
        )
        plot.scatter(*path_2d[0, [a, b]], s=60, marker="*", c="r", zorder=4, label="first frame")
        plot.set_aspect("equal", adjustable="datalim")
        plot.set_title(f"sparse cloud and camera path, {name} (principal axes {a + 1}-{b + 1})")
        plot.legend(loc="upper right", fontsize=8)
        figure.colorbar(dots, ax=plot, label="frame", shrink=0.8)
    row_of_point = pd.Series(np.arange(len(model.points)), index=model.points["point"].to_numpy())
    for column, j in enumerate(np.linspace(0, len(model.frame_index) - 1, frames).astype(int)):
        plot = figure.add_subplot(grid[1, column])
        observed = model.observations[model.observations["frame_pos"] == j]
        depth = transform(model.cam_from_world[j], xyz[row_of_point[observed["point"]]])[:, 2]
        plot.imshow(read_image(model.image_names[j]))
        dots = plot.scatter(observed["u"], observed["v"], s=4, c=depth, cmap="jet", linewidths=0)
        figure.colorbar(dots, ax=plot, label="SfM z-depth", shrink=0.7)
        segment = f" (SfM segment {model.segment[j]})" if model.segment.max() else ""
        plot.set_title(f"frame {model.frame_index[j]}{segment}: {len(observed)} points")
        plot.axis("off")
    summary = (
        f"{title}: {int(chosen['registered'])}/{int(chosen['frames'])} frames registered "
        f"(model {int(chosen['model'])} of {int(chosen['models'])}), {int(chosen['points'])} "
        f"points, track length {chosen['mean_track_length']:.1f}, reprojection error "
        f"{chosen['mean_reprojection_error_px']:.2f} px"
    )
    if model.segment.max():
        summary += (
            f"; {model.segment.max() + 1} SfM segments with {len(model.frame_index)} frames "
            "(top: segment 0)"
        )
    dropped = chosen.get("dropped", "")
    if isinstance(dropped, str) and dropped:
        summary += f"\n{int(chosen['dropped_frames'])} frames taken out by the frame checks"
    figure.suptitle(summary, fontsize=13)
    notes = []
    if isinstance(dropped, str) and dropped:
        notes.append(f"taken out: {textwrap.shorten(dropped, 400)}")
    problems = chosen["problems"] if isinstance(chosen["problems"], str) else ""
    if problems:
        notes.append(f"fails the quality checks: {problems}")
    if notes:
        wrapped = "\n".join(textwrap.fill(note, 220) for note in notes)
        figure.text(0.5, 0.005, wrapped, ha="center", va="bottom", c="r", fontsize=9)
    figure.savefig(path, dpi=80)
    plt.close(figure)
