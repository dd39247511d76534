"""Frame pairs for Siamese training: sampling and the tensors of one pair (paper, Fig. 1).

A pair is two registered frames j, k of one video, ``lo <= |j - k| <= hi`` registered frames
apart (paper: [5, 30]), both with at least ``min_points`` sparse points. Sample ``i`` of a
:class:`PairDataset` is drawn from a generator seeded by ``(seed, i)`` alone (which pair, which
direction, the augmentation of each frame), so an epoch gives the same data whatever the number
of DataLoader workers, and a resumed training sees exactly the data of an uninterrupted one.

The tensors of one pair (float32; B is added by the DataLoader)::

    image_j, image_k              (3, H, W)  network input in [-1, 1] (augmented when training)
    sparse_depth_j, sparse_depth_k (1, H, W) Z^s (eq. 3), 0 where no point projects
    soft_mask_j, soft_mask_k      (1, H, W)  M (eq. 5)
    sparse_flow_jk, sparse_flow_kj (2, H, W) F^s_{j,k}, F^s_{k,j} (eq. 4), normalised by (W, H)
    flow_mask_jk, flow_mask_kj    (1, H, W)  M_j, M_k where the sparse flow to the other frame
                                             is usable (SparseVideo.sparse_flow_mask)
    fov_mask                      (1, H, W)  1 inside the field of view
    K                             (3, 3)     intrinsics
    T_k_from_j, T_j_from_k        (4, 4)     relative poses
    target_j, target_k            (3, H, W)  with ``targets``: the frames not augmented, in
                                             [-1, 1] (what a photometric loss compares)
    image_l (target_l)            (3, H, W)  with ``third``: frame l = 2j - k, on the other side
                                             of j (k where that is outside the video), for the
                                             minimum reprojection of monodepth2
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from endodepth.geometry import relative_pose
from endodepth.learning.augmentation import augment_frame, photometric_augmentation
from endodepth.learning.model import to_network_input
from endodepth.training_data.sparse_video import SparseVideo

__all__ = ["EpochSampler", "PairDataset", "make_loader"]


class PairDataset(Dataset):
    """Random frame pairs over several videos of one resolution.

    Args:
        videos: the videos (e.g. a fold's training videos).
        interval: ``(lo, hi)`` allowed ``|j - k|`` in registered frames, inclusive.
        min_points: frames with fewer sparse points are never used.
        seed: base seed of the sampling and augmentation.
        augment: apply the photometric augmentation to each frame independently.
        names: one name per video for error messages (e.g. its folder).
        targets: also give each frame as recorded (``target_j``, ``target_k``).
        third: also give frame ``l = 2j - k`` (``image_l``, and ``target_l`` with ``targets``).
    """

    def __init__(
        self,
        videos: Sequence[SparseVideo],
        interval: tuple[int, int] = (5, 30),
        min_points: int = 10,
        seed: int = 0,
        augment: bool = False,
        names: Sequence[str] | None = None,
        targets: bool = False,
        third: bool = False,
    ) -> None:
        names = list(names) if names is not None else [f"video {i}" for i in range(len(videos))]
        if not videos:
            raise ValueError("PairDataset needs at least one video")
        sizes = {(v.height, v.width) for v in videos}
        if len(sizes) != 1:
            detail = ", ".join(
                f"{n}: {v.height}x{v.width}" for n, v in zip(names, videos, strict=True)
            )
            raise ValueError(f"all videos of a fold need one resolution, got {detail}")
        lo, hi = interval
        if not 1 <= lo <= hi:
            raise ValueError(f"frame interval must satisfy 1 <= lo <= hi, got {interval}")
        self.videos = list(videos)
        self.interval = (int(lo), int(hi))
        self.seed = int(seed)
        self.augment = augment
        self.targets = targets
        self.third = third
        self.pipeline = photometric_augmentation() if augment else None
        self.anchors, self.partners = self._eligible(min_points)
        if not self.anchors:
            raise ValueError(
                f"no frame pair {lo}..{hi} registered frames apart with >= {min_points} sparse "
                f"points each in {', '.join(names)}: check the sparse data or lower min_points"
            )

    def _eligible(self, min_points: int) -> tuple[list[tuple[int, int]], list[np.ndarray]]:
        lo, hi = self.interval
        anchors, partners = [], []
        for v, video in enumerate(self.videos):
            counts = np.array([np.count_nonzero(video.sparse_depth(j)) for j in range(len(video))])
            good = np.flatnonzero(counts >= min_points)
            for j in good:
                distance = np.abs(good - j)
                candidates = good[(distance >= lo) & (distance <= hi)]
                if len(candidates):
                    anchors.append((v, int(j)))
                    partners.append(candidates)
        return anchors, partners

    def pair(self, index: int) -> tuple[int, int, int]:
        """``(video, j, k)`` of sample ``index``."""
        rng = np.random.default_rng([self.seed, index])
        a = int(rng.integers(len(self.anchors)))
        v, j = self.anchors[a]
        k = int(rng.choice(self.partners[a]))
        return v, j, k

    def _image(self, video: SparseVideo, j: int, seed: int) -> torch.Tensor:
        image = np.asarray(video.images[j])
        if self.pipeline is not None:
            image = augment_frame(self.pipeline, image, video.mask, seed)
        return to_network_input(image[None])[0]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        v, j, k = self.pair(index)
        video = self.videos[v]
        seeds = np.random.default_rng([self.seed, index, 1]).integers(2**31, size=2)
        T_k_from_j = relative_pose(video.cam_from_world[j], video.cam_from_world[k])
        T_j_from_k = relative_pose(video.cam_from_world[k], video.cam_from_world[j])
        arrays = {
            "sparse_depth_j": video.sparse_depth(j)[None],
            "sparse_depth_k": video.sparse_depth(k)[None],
            "soft_mask_j": video.soft_mask(j)[None],
            "soft_mask_k": video.soft_mask(k)[None],
            "sparse_flow_jk": video.sparse_flow(j, k),
            "sparse_flow_kj": video.sparse_flow(k, j),
            "flow_mask_jk": video.sparse_flow_mask(j, k)[None],
            "flow_mask_kj": video.sparse_flow_mask(k, j)[None],
            "fov_mask": video.mask[None],
            "K": video.K,
            "T_k_from_j": T_k_from_j,
            "T_j_from_k": T_j_from_k,
        }
        sample = {
            name: torch.from_numpy(np.asarray(a, dtype=np.float32)) for name, a in arrays.items()
        }
        sample["image_j"] = self._image(video, j, int(seeds[0]))
        sample["image_k"] = self._image(video, k, int(seeds[1]))
        frames = {"j": j, "k": k}
        if self.third:
            across = 2 * j - k if 0 <= 2 * j - k < len(video) else k
            seed = np.random.default_rng([self.seed, index, 2]).integers(2**31)
            sample["image_l"] = self._image(video, across, int(seed))
            frames["l"] = across
        if self.targets:
            for name, frame in frames.items():
                sample[f"target_{name}"] = to_network_input(np.asarray(video.images[frame])[None])[
                    0
                ]
        return sample


class EpochSampler(Sampler[int]):
    """Sample numbers ``epoch * length .. (epoch + 1) * length - 1``; ``set_epoch`` moves on.

    It runs in the main process, so it works with persistent DataLoader workers.
    """

    def __init__(self, length: int, epoch: int = 0) -> None:
        self.length = length
        self.epoch = epoch

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[int]:
        return iter(range(self.epoch * self.length, (self.epoch + 1) * self.length))


def _worker_init(_: int) -> None:
    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def make_loader(
    dataset: PairDataset, sampler: Sampler[int], batch_size: int, num_workers: int, pin: bool
) -> DataLoader:
    """DataLoader of pair batches, workers prefetching ahead of the training step.

    Workers are spawned, not forked: a fork after OpenCV's or OpenMP's thread pools have run
    in the parent can deadlock the worker (seen in the test suite).
    """
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        prefetch_factor=4 if num_workers > 0 else None,
        worker_init_fn=_worker_init if num_workers > 0 else None,
        multiprocessing_context="spawn" if num_workers > 0 else None,
        pin_memory=pin,
    )
