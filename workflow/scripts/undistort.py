"""Rule undistort: undistorted frames, field-of-view mask and pinhole camera of one video."""

import logging

from endodepth.rule_log import log_to
from endodepth.training_data.calibration import load_calibration
from endodepth.training_data.undistortion import raw_fov_mask, write_undistorted
from endodepth.video import read_frames

log_to(snakemake.log[0])
settings = snakemake.params.undistort
video = snakemake.input.video
step = settings["frame_step"]
try:
    calibration = load_calibration(snakemake.input.calibration)
    frames = read_frames(video)
    raw_mask = raw_fov_mask(frames[::step], settings["mask_threshold"])
    count = write_undistorted(
        snakemake.output[0],
        zip(range(0, len(frames), step), frames[::step], strict=True),
        calibration.camera,
        raw_mask,
        settings["mask_erosion_px"],
    )
    share = 100 * raw_mask.mean()
    logging.info("%s: %d frames undistorted, field of view %.1f %%", video, count, share)
except Exception:
    logging.exception("undistortion of %s failed", video)
    raise
