"""Rule calibrate: checkerboard calibration of one camera (see docs/training-data.md)."""

import logging

from endodepth.rule_log import log_to
from endodepth.training_data.calibration import calibrate_camera, save_calibration
from endodepth.video import read_frames

log_to(snakemake.log[0])
settings = snakemake.params.calibration
video = snakemake.input.video
try:
    calibration = calibrate_camera(
        read_frames(video)[:: settings["frame_step"]],
        inner_corners=tuple(settings["board"]["inner_corners"]),
        square_mm=settings["board"]["square_mm"],
        min_views=settings["min_views"],
        max_views=settings["max_views"],
        fix_k3=settings["fix_k3"],
        fix_tangential=settings["fix_tangential"],
        detector=settings["detector"],
        source=video,
    )
    save_calibration(snakemake.output[0], calibration)
except Exception:
    logging.exception("calibration of camera %s failed", snakemake.wildcards.camera)
    raise
