"""SfM's deterministic mode (``sfm.deterministic``): the same video gives the same model."""

import numpy as np
import pytest
from test_undistortion import LENS
from training_data_scene import CAMERA, render_terrain

from endodepth.camera import fov_mask
from endodepth.training_data.sfm import SfmModel, SfmOptions, read_model, reconstruct_frames
from endodepth.training_data.undistortion import read_undistorted, write_undistorted


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    folder = tmp_path_factory.mktemp("determinism") / "undistorted"
    video = render_terrain(24, seed=7)
    write_undistorted(folder, enumerate(video.frames), LENS, fov_mask(CAMERA), 3)
    return read_undistorted(folder)


def deterministic_model(frames, output, threads: int) -> SfmModel:
    reconstruct_frames(
        frames.images,
        frames.image_names(),
        frames.mask_path,
        frames.camera().K,
        output,
        SfmOptions(deterministic=True),
        threads=threads,
    )
    return read_model(output)


def assert_identical(first: SfmModel, second: SfmModel) -> None:
    assert len(first.points) > 500
    assert len(first.points) == len(second.points)
    np.testing.assert_array_equal(first.points.to_numpy(), second.points.to_numpy())
    np.testing.assert_array_equal(first.cam_from_world, second.cam_from_world)
    np.testing.assert_array_equal(first.frame_index, second.frame_index)
    assert first.observations.equals(second.observations)


def test_two_runs_give_identical_models(frames, tmp_path):
    assert_identical(
        deterministic_model(frames, tmp_path / "sfm0", threads=2),
        deterministic_model(frames, tmp_path / "sfm1", threads=2),
    )


def test_extraction_threads_do_not_change_the_model(frames, tmp_path):
    """Extraction runs on every thread given; the images' ids are fixed before it starts."""
    assert_identical(
        deterministic_model(frames, tmp_path / "one", threads=1),
        deterministic_model(frames, tmp_path / "two", threads=2),
    )
