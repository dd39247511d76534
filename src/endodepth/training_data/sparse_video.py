"""The sparse-form training data of one video and its one reader (paper, "Training Data").

A ``SparseVideo`` holds, at training resolution, the registered frames of a video, their camera
poses, the filtered SfM points and the smoothed point visibility. From these it forms, for any
frame pair (j, k), the sparse depth map Z^s_j (eq. 3), the sparse soft mask M_j (eq. 5) and the
sparse flow map F^s_{j,k} (eq. 4). Frames are addressed by their position ``j`` in the list of
registered frames (``frame_index[j]`` is the frame's index in the video). A video that SfM split
into segments (``endodepth.training_data.sfm``) holds the frames of all of them, ``segment[j]``
naming each frame's; depth and soft masks are per frame, but a flow (and a pair) needs two frames
of one segment: :meth:`SparseVideo.segment_videos` splits the video into one per segment.

On disk (one folder per video, written by the ``sparse_data`` stage)::

    camera.json         pinhole camera at training resolution (endodepth.camera format)
    grid.json           raw -> undistorted -> cropped -> training grid (endodepth.grid format)
    frames.parquet      frame_pos, frame, segment, qw, qx, qy, qz, tx, ty, tz
                                                                      (endodepth.poses table)
    points.parquet      point, x, y, z, track_length, weight          (world frame, SfM units)
    observations.parquet frame_pos, point, u, v, depth                (smoothed visibility, inside
                                                                       the mask, depth > 0)
    images.npy          (N, H, W, 3) uint8 RGB, undistorted, cropped, downsampled
    mask.npy            (H, W) uint8, 1 inside the (eroded) field of view
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from endodepth.camera import Camera, read_camera, write_camera
from endodepth.geometry import project
from endodepth.grid import GridMapping, read_grid, write_grid
from endodepth.poses import read_pose_table, write_pose_table

__all__ = [
    "SparseVideo",
    "load_sparse_grid",
    "load_sparse_video",
    "save_sparse_grid",
    "save_sparse_video",
]

OBSERVATION_COLUMNS = ["frame_pos", "point", "u", "v", "depth"]
POINT_COLUMNS = ["point", "x", "y", "z", "track_length", "weight"]
GRID_FILE = "grid.json"


@dataclass(frozen=True)
class SparseVideo:
    """Sparse-form data of one video at training resolution.

    Attributes:
        images: ``(N, H, W, 3)`` uint8 RGB registered frames.
        mask: ``(H, W)`` bool field-of-view mask.
        K: ``(3, 3)`` float64 intrinsics.
        frame_index: ``(N,)`` int index of each registered frame in the video.
        cam_from_world: ``(N, 4, 4)`` float64 world-to-camera poses.
        points: table with columns ``point, x, y, z, track_length, weight`` (weight: the soft-mask
            value of the point, eq. 5).
        observations: table with columns ``frame_pos, point, u, v, depth``: point ``point`` counts
            as visible in registered frame ``frame_pos``, where it projects to ``(u, v)`` at z-depth
            ``depth``.
        segment: ``(N,)`` int SfM segment of each frame (default: all 0); the poses and points of
            two segments are in different world frames.
    """

    images: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    frame_index: np.ndarray
    cam_from_world: np.ndarray
    points: pd.DataFrame
    observations: pd.DataFrame
    segment: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, h, w = self.images.shape[:3]
        if self.mask.shape != (h, w):
            raise ValueError(f"mask shape {self.mask.shape} does not match images {(h, w)}")
        if len(self.frame_index) != n or self.cam_from_world.shape != (n, 4, 4):
            raise ValueError(f"need {n} frame indices and (N, 4, 4) poses for {n} images")
        if self.segment is None:
            object.__setattr__(self, "segment", np.zeros(n, dtype=np.int64))
        if len(self.segment) != n:
            raise ValueError(f"need {n} segments for {n} images, got {len(self.segment)}")

    @property
    def segment_count(self) -> int:
        """The number of SfM segments the frames come from."""
        return len(np.unique(self.segment))

    def segment_videos(self) -> list[SparseVideo]:
        """One :class:`SparseVideo` per SfM segment, in segment order (``[self]`` for one)."""
        if np.all(self.segment == self.segment[0]):
            return [self]
        return [self.frames(self.segment == s) for s in np.unique(self.segment)]

    def frames(self, selected: np.ndarray) -> SparseVideo:
        """The video of the frames ``selected: (N,)`` bool, with their observations and points."""
        keep = np.flatnonzero(selected)
        position = np.full(len(self), -1, dtype=np.int64)
        position[keep] = np.arange(len(keep))
        observed = self.observations[selected[self.observations["frame_pos"].to_numpy()]]
        observed = observed.assign(frame_pos=position[observed["frame_pos"].to_numpy()])
        return SparseVideo(
            images=self.images[keep],
            mask=self.mask,
            K=self.K,
            frame_index=self.frame_index[keep],
            cam_from_world=self.cam_from_world[keep],
            points=self.points[self.points["point"].isin(observed["point"])],
            observations=observed.reset_index(drop=True),
            segment=self.segment[keep],
        )

    @property
    def height(self) -> int:
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        return int(self.images.shape[2])

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @cached_property
    def _xyz(self) -> np.ndarray:
        return self.points[["x", "y", "z"]].to_numpy(np.float64)

    @cached_property
    def _row_of_point(self) -> pd.Series:
        return pd.Series(np.arange(len(self.points)), index=self.points["point"].to_numpy())

    @cached_property
    def _per_frame(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per frame: flat pixel index, point row, precise (u, v) and depth, one point a pixel.

        Where several points round to one pixel the nearest one is kept.
        """
        obs = self.observations
        pixel_u = np.rint(obs["u"].to_numpy()).astype(np.int64)
        pixel_v = np.rint(obs["v"].to_numpy()).astype(np.int64)
        flat = pixel_v * self.width + pixel_u
        frame_pos = obs["frame_pos"].to_numpy()
        depth = obs["depth"].to_numpy(np.float64)
        order = np.lexsort((depth, flat, frame_pos))
        first = np.ones(len(order), dtype=bool)
        key = np.stack([frame_pos[order], flat[order]])
        first[1:] = np.any(key[:, 1:] != key[:, :-1], axis=0)
        kept = order[first]
        rows = self._row_of_point.loc[obs["point"].to_numpy()[kept]].to_numpy()
        uv = obs[["u", "v"]].to_numpy(np.float64)[kept]
        bounds = np.searchsorted(frame_pos[kept], np.arange(len(self) + 1))
        return [
            (flat[kept][a:b], rows[a:b], uv[a:b], depth[kept][a:b])
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]

    def _scatter(self, flat: np.ndarray, values: np.ndarray, channels: int = 1) -> np.ndarray:
        out = np.zeros((channels, self.height * self.width), dtype=np.float32)
        out[:, flat] = values.reshape(channels, -1)
        return out.reshape(channels, self.height, self.width)

    def sparse_depth(self, j: int) -> np.ndarray:
        """Sparse depth map Z^s_j (eq. 3): ``(H, W)`` float32, 0 where no point projects."""
        flat, _, _, depth = self._per_frame[j]
        return self._scatter(flat, depth)[0]

    def soft_mask(self, j: int) -> np.ndarray:
        """Sparse soft mask M_j (eq. 5): ``(H, W)`` float32, the point weights, 0 elsewhere."""
        flat, rows, _, _ = self._per_frame[j]
        return self._scatter(flat, self.points["weight"].to_numpy()[rows])[0]

    def _flow(self, j: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat pixels, normalised flows ``(P, 2)`` and depths in frame k of frame j's points."""
        flat, rows, uv_j, _ = self._per_frame[j]
        cam_k_points = self._xyz[rows] @ self.cam_from_world[k, :3, :3].T
        uv_k, z_k = project(cam_k_points + self.cam_from_world[k, :3, 3], self.K)
        with np.errstate(invalid="ignore"):
            flow = (uv_k - uv_j) / np.array([self.width, self.height])
        return flat, np.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0), z_k

    def sparse_flow(self, j: int, k: int) -> np.ndarray:
        """Sparse flow map F^s_{j,k} (eq. 4): ``(2, H, W)`` float32, normalised by (W, H).

        The flow at a point's pixel in frame j is its projection in frame k minus its
        projection in frame j; its visibility in frame k is not required (as in the paper).
        """
        flat, flow, _ = self._flow(j, k)
        return self._scatter(flat, flow.T, channels=2)

    def sparse_flow_mask(self, j: int, k: int, max_flow: float = 1.0) -> np.ndarray:
        """The soft mask M_j (eq. 5) restricted to the points whose flow to frame k is usable.

        ``(H, W)`` float32. A point counts when it lies in front of camera k and moves by at
        most ``max_flow`` image sizes: near camera k's image plane the projection (and so
        F^s_{j,k}) diverges, and one such point would outweigh all others in the L1 loss of
        eq. 10. The paper does not say; with forward camera motion in a narrow passage,
        points on the walls beside frame j often pass behind frame k's camera.
        """
        flat, flow, z_k = self._flow(j, k)
        usable = (z_k > 0) & (np.abs(flow).max(axis=1) <= max_flow)
        weights = self.points["weight"].to_numpy()[self._per_frame[j][1]] * usable
        return self._scatter(flat, weights)[0]


def save_sparse_video(folder: str | Path, video: SparseVideo) -> None:
    """Write ``video`` to ``folder`` in the layout of this module's docstring."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_camera(folder / "camera.json", Camera.pinhole(video.K, video.width, video.height))
    index = {"frame_pos": np.arange(len(video)), "frame": video.frame_index}
    index["segment"] = video.segment
    write_pose_table(folder / "frames.parquet", index, video.cam_from_world)
    video.points[POINT_COLUMNS].to_parquet(folder / "points.parquet", index=False)
    video.observations[OBSERVATION_COLUMNS].to_parquet(folder / "observations.parquet", index=False)
    np.save(folder / "images.npy", video.images)
    np.save(folder / "mask.npy", video.mask.astype(np.uint8))


def load_sparse_video(folder: str | Path, mmap: bool = False) -> SparseVideo:
    """Read a video's sparse-form data written by :func:`save_sparse_video`.

    ``mmap`` memory-maps the frames instead of reading them (for large videos).
    """
    folder = Path(folder)
    missing = [
        name
        for name in ["camera.json", "frames.parquet", "points.parquet", "observations.parquet"]
        + ["images.npy", "mask.npy"]
        if not (folder / name).is_file()
    ]
    if missing:
        raise FileNotFoundError(
            f"{folder} is not a sparse-data folder: missing {', '.join(missing)}; "
            "rerun the sparse_data stage for this video"
        )
    frames, cam_from_world = read_pose_table(
        folder / "frames.parquet", ["frame_pos", "frame", "segment"]
    )
    return SparseVideo(
        images=np.load(folder / "images.npy", mmap_mode="r" if mmap else None),
        mask=np.load(folder / "mask.npy").astype(bool),
        K=read_camera(folder / "camera.json").K,
        frame_index=frames["frame"].to_numpy(np.int64),
        cam_from_world=cam_from_world,
        points=pd.read_parquet(folder / "points.parquet"),
        observations=pd.read_parquet(folder / "observations.parquet"),
        segment=frames["segment"].to_numpy(np.int64),
    )


def save_sparse_grid(folder: str | Path, grid: GridMapping) -> None:
    """Write the video's grid mapping (``grid.json``) into its sparse-data ``folder``."""
    write_grid(Path(folder) / GRID_FILE, grid)


def load_sparse_grid(folder: str | Path) -> GridMapping:
    """The grid mapping written by :func:`save_sparse_grid`: how the training grid of the
    sparse data relates to the raw video frames."""
    return read_grid(Path(folder) / GRID_FILE)
