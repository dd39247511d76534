"""SfM's deterministic mode (``sfm.deterministic``): the same video gives the same model."""

import numpy as np
from test_undistortion import LENS
from training_data_scene import CAMERA, render_terrain

from endodepth.camera import fov_mask
from endodepth.training_data.sfm import SfmOptions, read_model, reconstruct
from endodepth.training_data.undistortion import read_undistorted, write_undistorted


def test_two_runs_give_identical_models(tmp_path):
    video = render_terrain(24, seed=7)
    write_undistorted(tmp_path / "undistorted", enumerate(video.frames), LENS, fov_mask(CAMERA), 3)
    folder = read_undistorted(tmp_path / "undistorted")
    models = []
    for run in range(2):
        reconstruct(
            folder.images,
            folder.image_names(),
            folder.mask_path,
            folder.camera().K,
            tmp_path / f"sfm{run}",
            SfmOptions(deterministic=True),
            threads=2,
        )
        models.append(read_model(tmp_path / f"sfm{run}"))
    first, second = models
    assert len(first.points) > 500
    assert len(first.points) == len(second.points)
    np.testing.assert_array_equal(first.points.to_numpy(), second.points.to_numpy())
    np.testing.assert_array_equal(first.cam_from_world, second.cam_from_world)
    np.testing.assert_array_equal(first.frame_index, second.frame_index)
    assert first.observations.equals(second.observations)
