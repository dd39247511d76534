"""Training loop: reproducible, resumable, skips non-finite steps, writes loadable outputs."""

from __future__ import annotations

import contextlib
import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import default_collate

from endodepth.learning.model import FCDenseNet, ModelOptions, load_model
from endodepth.learning.objectives import make_objective
from endodepth.learning.pairs import PairDataset
from endodepth.learning.training import (
    TrainingOptions,
    TrainingOutputs,
    data_fingerprint,
    pair_datasets,
    train,
)
from endodepth.synthetic.surface_scene import make_video, surface_mesh
from endodepth.training_data.sparse_video import load_sparse_video, save_sparse_video

MODEL = ModelOptions(
    first_channels=8, growth=4, down_layers=(2, 2, 2), bottleneck_layers=2, up_layers=(2, 2, 2)
)
OPTIONS = TrainingOptions(
    epochs=2,
    pairs_per_epoch=8,
    validation_pairs=4,
    batch_size=4,
    frame_interval=(2, 6),
    lambda_2_switch_epoch=1,
    lr_half_cycle_steps=2,
    device="cpu",
    autocast="off",
    num_workers=0,
    seed=11,
)


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models: one thread is faster, and immune to a busy second core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("sparse")
    scene = surface_mesh()
    paths = []
    for i, name in enumerate(["train_a", "train_b", "validation"]):
        video, _ = make_video(n_frames=12, height=32, width=40, n_points=800, seed=i, scene=scene)
        save_sparse_video(root / name, video)
        paths.append(root / name)
    return paths


def run(folders, folder, options=OPTIONS) -> pd.DataFrame:
    return train(options, MODEL, folders[:2], folders[2:], TrainingOutputs.in_folder(folder))


def weights(folder) -> dict[str, torch.Tensor]:
    return torch.load(folder / "checkpoints" / "last.pt", weights_only=True)["state_dict"]


def assert_same_weights(a, b) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


def test_training_writes_outputs_and_is_reproducible(folders, tmp_path) -> None:
    history = run(folders, tmp_path / "a")
    run(folders, tmp_path / "b")
    assert_same_weights(weights(tmp_path / "a"), weights(tmp_path / "b"))
    assert list(history["epoch"]) == [0, 1]
    assert list(history["lambda_2"]) == [0.1, 5.0]
    assert np.isfinite(history[["train_loss", "val_loss", "val_sfl", "val_dcl"]]).all().all()
    curves = pd.read_csv(tmp_path / "a" / "training_curves.csv")
    pd.testing.assert_frame_equal(curves, history, check_dtype=False)
    assert (tmp_path / "a" / "training_curves.png").stat().st_size > 1000
    best = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    assert best["val_loss"] == pytest.approx(history["val_loss"].min())
    model = load_model(tmp_path / "a" / "model.pt")
    assert model(torch.zeros(1, 3, 32, 40)).shape == (1, 1, 32, 40)


def test_resumed_training_equals_an_uninterrupted_one(folders, tmp_path) -> None:
    run(folders, tmp_path / "full")
    first = run(
        folders, tmp_path / "resumed", OPTIONS.__class__(**{**OPTIONS.__dict__, "epochs": 1})
    )
    assert list(first["epoch"]) == [0]
    (tmp_path / "resumed" / "model.pt").unlink()  # as Snakemake does after a killed job
    history = run(folders, tmp_path / "resumed")
    assert list(history["epoch"]) == [0, 1]
    assert_same_weights(weights(tmp_path / "full"), weights(tmp_path / "resumed"))
    full = pd.read_csv(tmp_path / "full" / "training_curves.csv")
    columns = ["train_loss", "val_loss", "lr", "lambda_2"]
    pd.testing.assert_frame_equal(history[columns], full[columns])
    model = (tmp_path / "full" / "model.pt").read_bytes()
    assert (tmp_path / "resumed" / "model.pt").read_bytes() == model


def test_training_in_two_parts_is_reproducible_and_resumes(folders, tmp_path) -> None:
    """``batch_parts`` 2: the same weights from two runs and from a run resumed after its first
    epoch; batch norm over half batches changes the weights. The job's 2 threads become one per
    part while training and are restored after."""
    torch.set_num_threads(2)
    options = dataclasses.replace(OPTIONS, batch_parts=2)
    run(folders, tmp_path / "a", options)
    run(folders, tmp_path / "b", options)
    assert_same_weights(weights(tmp_path / "a"), weights(tmp_path / "b"))
    run(folders, tmp_path / "resumed", dataclasses.replace(options, epochs=1))
    (tmp_path / "resumed" / "model.pt").unlink()
    run(folders, tmp_path / "resumed", options)
    assert_same_weights(weights(tmp_path / "a"), weights(tmp_path / "resumed"))
    run(folders, tmp_path / "one", OPTIONS)
    one, two = weights(tmp_path / "one"), weights(tmp_path / "a")
    assert any(not torch.equal(one[name], two[name]) for name in one)
    assert torch.get_num_threads() == 2


def test_outputs_deleted_after_a_kill_are_restored(folders, tmp_path) -> None:
    run(folders, tmp_path / "k")
    best = torch.load(tmp_path / "k" / "model.pt", weights_only=True)
    for name in ["model.pt", "training_curves.csv", "training_curves.png"]:
        (tmp_path / "k" / name).unlink()
    history = run(folders, tmp_path / "k")
    assert list(history["epoch"]) == [0, 1]
    restored = torch.load(tmp_path / "k" / "model.pt", weights_only=True)
    assert restored["epoch"] == best["epoch"]
    assert_same_weights(restored["state_dict"], best["state_dict"])
    assert (tmp_path / "k" / "training_curves.png").is_file()


def test_changed_options_do_not_resume(folders, tmp_path) -> None:
    run(folders, tmp_path / "x")
    other = OPTIONS.__class__(**{**OPTIONS.__dict__, "lr_max": 2e-3})
    history = run(folders, tmp_path / "x", other)
    assert list(history["epoch"]) == [0, 1]


def test_changed_training_data_do_not_resume(folders, tmp_path) -> None:
    """A new video or a rerun stage before training changes the sparse data: Snakemake reruns
    the training, which must start over instead of returning the finished run's model."""
    run(folders, tmp_path / "d")
    before = weights(tmp_path / "d")
    video = load_sparse_video(folders[1])
    save_sparse_video(tmp_path / "changed", dataclasses.replace(video, images=255 - video.images))
    history = train(
        OPTIONS,
        MODEL,
        [folders[0], tmp_path / "changed"],
        folders[2:],
        TrainingOutputs.in_folder(tmp_path / "d"),
    )
    assert list(history["epoch"]) == [0, 1]
    after = weights(tmp_path / "d")
    assert any(not torch.equal(before[name], after[name]) for name in before)
    assert data_fingerprint(folders[:2], folders[2:]) != data_fingerprint(folders[2:], folders[:2])


def test_non_finite_loss_skips_the_step(folders, tmp_path) -> None:
    from endodepth.training_data.sparse_video import load_sparse_video

    video = load_sparse_video(folders[0])
    poses = video.cam_from_world.copy()
    poses[:, 0, 3] = np.nan
    broken = tmp_path / "broken"
    save_sparse_video(broken, video.__class__(**{**video.__dict__, "cam_from_world": poses}))
    options = OPTIONS.__class__(**{**OPTIONS.__dict__, "epochs": 1})
    out = TrainingOutputs.in_folder(tmp_path / "out")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        history = train(options, MODEL, [broken], folders[2:], out)
    assert not [w for w in caught if "lr_scheduler.step()" in str(w.message)]
    assert history["skipped_steps"].iloc[0] == 2
    torch.manual_seed(OPTIONS.seed)
    initial = FCDenseNet(MODEL).state_dict()
    trained = weights(tmp_path / "out")
    for name, value in initial.items():
        if "running" not in name and "num_batches" not in name:
            assert torch.equal(value, trained[name]), name


PHOTOMETRIC = OPTIONS.__class__(
    **{**OPTIONS.__dict__, "objective": "photometric", "optimizer": "adam", "auto_mask": True}
)


def test_minimum_reprojection_scores_frame_j_from_k_and_l(folders, tmp_path) -> None:
    options = PHOTOMETRIC.__class__(**{**PHOTOMETRIC.__dict__, "min_reprojection": True})
    videos = [load_sparse_video(folder) for folder in folders[:2]]
    dataset = PairDataset(videos, (2, 6), seed=3, targets=True, third=True)
    batch = default_collate([dataset[i] for i in range(4)])
    objective = make_objective(FCDenseNet(MODEL), options)
    photometric, smoothness = objective(batch, contextlib.nullcontext())
    (photometric.sum() + smoothness.sum()).backward()
    for part in (objective.model, objective.pose):
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())
    hidden = batch | {"target_l": torch.ones_like(batch["target_l"])}  # l sees nothing useful
    worse, _ = objective(hidden, contextlib.nullcontext())
    assert not torch.equal(worse, photometric)  # frame l takes part in the minimum
    history = run(folders, tmp_path / "out", options)
    assert np.isfinite(history[["val_loss", "val_photometric", "val_smoothness"]]).all().all()


def test_photometric_training_resumes_with_its_pose_network(folders, tmp_path) -> None:
    history = run(folders, tmp_path / "full", PHOTOMETRIC)
    assert np.isfinite(history[["val_loss", "val_photometric", "val_smoothness"]]).all().all()
    assert "val_sfl" not in history
    short = PHOTOMETRIC.__class__(**{**PHOTOMETRIC.__dict__, "epochs": 1})
    run(folders, tmp_path / "resumed", short)
    (tmp_path / "resumed" / "model.pt").unlink()
    run(folders, tmp_path / "resumed", PHOTOMETRIC)
    full = torch.load(tmp_path / "full" / "checkpoints" / "last.pt", weights_only=True)
    resumed = torch.load(tmp_path / "resumed" / "checkpoints" / "last.pt", weights_only=True)
    assert any(name.startswith("pose.") for name in full["objective"])
    assert_same_weights(full["objective"], resumed["objective"])
    model = load_model(tmp_path / "full" / "model.pt")  # the depth network alone
    assert model(torch.zeros(1, 3, 32, 40)).shape == (1, 1, 32, 40)


def test_pairs_of_a_segmented_video_stay_within_a_segment(folders, tmp_path) -> None:
    video = load_sparse_video(folders[0])
    segment = (np.arange(len(video)) >= 5).astype(np.int64)
    save_sparse_video(tmp_path / "split", dataclasses.replace(video, segment=segment))
    train_set, _ = pair_datasets(OPTIONS, [tmp_path / "split"], folders[2:])
    assert [v.segment[0] for v in train_set.videos] == [0, 1]
    first = {int(f): s for f, s in zip(video.frame_index, segment, strict=True)}
    for index in range(200):
        v, j, k = train_set.pair(index)
        frames = train_set.videos[v].frame_index
        assert first[int(frames[j])] == first[int(frames[k])]
    whole = pair_datasets(OPTIONS, [folders[0]], folders[2:])[0]
    pairs = [whole.pair(i) for i in range(200)]
    assert any((j < 5) != (k < 5) for _, j, k in pairs)  # one segment: pairs cross frame 5
