"""Rule undistort: undistorted frames, field-of-view mask and pinhole camera of one video."""

import logging

from endodepth.rule_log import log_to
from endodepth.training_data.calibration import load_calibration
from endodepth.training_data.undistortion import (
    UndistortionOptions,
    raw_fov_mask,
    write_undistorted,
)
from endodepth.video import read_frames

video = snakemake.input.video
log_to(snakemake.log[0], f"undistortion of {video}")
options = UndistortionOptions.from_config(snakemake.params.undistort)
step = options.frame_step
calibration = load_calibration(snakemake.input.calibration)
frames = read_frames(video)
raw_mask = raw_fov_mask(frames[::step], options.mask_threshold)
count = write_undistorted(
    snakemake.output[0],
    zip(range(0, len(frames), step), frames[::step], strict=True),
    calibration.camera,
    raw_mask,
    options.mask_erosion_px,
)
share = 100 * raw_mask.mean()
logging.info("%s: %d frames undistorted, field of view %.1f %%", video, count, share)
