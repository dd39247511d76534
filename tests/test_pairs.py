"""Pair sampling and the tensors of a pair, against the generated scene's geometry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from endodepth.geometry import backproject, project, transform
from endodepth.learning.augmentation import augment_frame, photometric_augmentation
from endodepth.learning.model import to_network_input
from endodepth.learning.pairs import EpochSampler, PairDataset, make_loader
from endodepth.synthetic.surface_scene import make_video


@pytest.fixture(scope="module")
def video():
    return make_video(n_frames=40, seed=3)


def test_pairs_are_within_the_interval_and_deterministic(video) -> None:
    sparse, _ = video
    dataset = PairDataset([sparse, sparse], interval=(5, 30), seed=4)
    pairs = [dataset.pair(i) for i in range(300)]
    distances = np.array([abs(j - k) for _, j, k in pairs])
    assert distances.min() >= 5 and distances.max() <= 30
    assert {v for v, _, _ in pairs} == {0, 1}
    assert any(j < k for _, j, k in pairs) and any(j > k for _, j, k in pairs)
    assert pairs == [PairDataset([sparse, sparse], seed=4).pair(i) for i in range(300)]
    assert pairs != [PairDataset([sparse, sparse], seed=5).pair(i) for i in range(300)]


def test_pair_tensors_agree_with_the_scene(video) -> None:
    sparse, depth = video
    sample = PairDataset([sparse], seed=1)[7]
    _, j, k = PairDataset([sparse], seed=1).pair(7)
    T = sample["T_k_from_j"].double().numpy()
    np.testing.assert_allclose(T @ sample["T_j_from_k"].double().numpy(), np.eye(4), atol=1e-5)
    points = sample["sparse_depth_j"][0].numpy() > 0
    np.testing.assert_allclose(
        sample["sparse_depth_j"][0].numpy()[points], depth[j][points], rtol=0.02
    )
    # The sparse flow at a point's pixel is about the flow of the true depth there.
    world = backproject(depth[j], sparse.K)[points]
    uv_k, _ = project(transform(T, world), sparse.K)
    v, u = np.nonzero(points)
    flow = (uv_k - np.stack([u, v], 1)) / [sparse.width, sparse.height]
    error = np.abs(sample["sparse_flow_jk"].numpy()[:, v, u].T - flow) * [
        sparse.width,
        sparse.height,
    ]
    assert np.median(error) < 0.5
    assert sample["image_j"].shape == (3, sparse.height, sparse.width)
    assert sample["image_j"].min() >= -1 and sample["image_j"].max() <= 1
    assert set(np.unique(sample["fov_mask"].numpy())) == {0.0, 1.0}


def test_the_third_frame_lies_across_j_from_k_and_leaves_the_pair_as_it_was(video) -> None:
    sparse, _ = video
    plain = PairDataset([sparse], interval=(2, 6), seed=1, augment=True, targets=True)
    triple = PairDataset([sparse], interval=(2, 6), seed=1, augment=True, targets=True, third=True)
    mirrored = 0
    for index in range(40):
        _, j, k = triple.pair(index)
        sample, before = triple[index], plain[index]
        for name, tensor in before.items():
            assert torch.equal(sample[name], tensor), name
        across = 2 * j - k if 0 <= 2 * j - k < len(sparse) else k
        recorded = to_network_input(np.asarray(sparse.images[across])[None])[0]
        assert torch.equal(sample["target_l"], recorded)
        assert sample["image_l"].shape == sample["image_j"].shape
        mirrored += across != k
    assert mirrored > 20


def test_augmentation_is_seeded_independent_and_keeps_the_border(video) -> None:
    sparse, _ = video
    pipeline = photometric_augmentation()
    image = sparse.images[0]
    a = augment_frame(pipeline, image, sparse.mask, 1)
    assert np.array_equal(a, augment_frame(pipeline, image, sparse.mask, 1))
    others = [augment_frame(pipeline, image, sparse.mask, s) for s in range(2, 8)]
    assert any(not np.array_equal(a, b) for b in others)
    assert all((b[~sparse.mask] == 0).all() for b in others)
    dataset = PairDataset([sparse], augment=True, seed=2)
    plain = PairDataset([sparse], augment=False, seed=2)
    assert not torch.equal(dataset[0]["image_j"], plain[0]["image_j"])
    assert torch.equal(dataset[0]["sparse_flow_jk"], plain[0]["sparse_flow_jk"])


def test_loader_batches_do_not_depend_on_workers(video) -> None:
    sparse, _ = video
    dataset = PairDataset([sparse], augment=True, seed=3)
    batches = []
    for workers in (0, 1):
        sampler = EpochSampler(6, epoch=2)
        batches.append(list(make_loader(dataset, sampler, 3, workers, pin=False)))
    for a, b in zip(*batches, strict=True):
        for name in a:
            assert torch.equal(a[name], b[name]), name


def test_bad_input_is_named(video) -> None:
    sparse, _ = video
    small = make_video(n_frames=8, height=32, width=40, n_points=200)[0]
    with pytest.raises(ValueError, match="one resolution"):
        PairDataset([sparse, small], names=["a", "b"])
    with pytest.raises(ValueError, match="no frame pair"):
        PairDataset([small], interval=(10, 30), names=["short"])
