"""Rule calibrate: checkerboard calibration of one camera (see docs/training-data.md)."""

from endodepth.rule_log import log_to
from endodepth.training_data.calibration import (
    CalibrationOptions,
    calibrate_camera,
    save_calibration,
)
from endodepth.video import read_frames

log_to(snakemake.log[0], f"calibration of camera {snakemake.wildcards.camera}")
video = snakemake.input.video
calibration = calibrate_camera(
    read_frames(video), CalibrationOptions.from_config(snakemake.params.calibration), source=video
)
save_calibration(snakemake.output[0], calibration)
