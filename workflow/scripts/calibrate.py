"""Rule calibrate: one camera's calibration, from its checkerboard recording or its known
intrinsics file (see docs/training-data.md)."""

import logging

from endodepth.atomic import exclusive_job
from endodepth.camera import read_intrinsics
from endodepth.rule_log import log_to
from endodepth.training_data.calibration import (
    CalibrationOptions,
    Checkerboard,
    calibrate_camera,
    known_calibration,
    save_calibration,
)
from endodepth.video import iter_frames

log_to(snakemake.log[0], f"calibration of camera {snakemake.wildcards.camera}")
with exclusive_job(snakemake.output[0]):
    if snakemake.input.get("intrinsics"):
        calibration = known_calibration(read_intrinsics(snakemake.input.intrinsics))
        logging.info("known intrinsics from %s", snakemake.input.intrinsics)
    else:
        recording = snakemake.input.recording
        board = snakemake.params.board
        calibration = calibrate_camera(
            (frame for _, frame in iter_frames(recording)),
            Checkerboard((board["columns"], board["rows"]), board["square_mm"]),
            CalibrationOptions.from_config(snakemake.params.calibration),
            source=recording,
        )
    save_calibration(snakemake.output[0], calibration)
