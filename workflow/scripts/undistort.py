"""Rule undistort: undistorted frames, field-of-view mask and pinhole camera of one video."""

import logging

from endodepth.atomic import exclusive_job
from endodepth.rule_log import log_to
from endodepth.training_data.calibration import load_calibration
from endodepth.training_data.undistortion import (
    UndistortionOptions,
    check_field_of_view,
    processing_camera,
    raw_fov_mask,
    read_fov_mask,
    to_processing,
    write_undistorted,
)
from endodepth.video import iter_frames

video = snakemake.input.video
log_to(snakemake.log[0], f"undistortion of {video}")
with exclusive_job(snakemake.output[0]):
    options = UndistortionOptions.from_config(snakemake.params.undistort)
    segment = snakemake.params.segment
    recorded = load_calibration(snakemake.input.calibration).camera
    camera = processing_camera(recorded, options.processing_width, snakemake.input.calibration)
    stride = segment["stride"] * options.frame_step
    frames = (
        (index, to_processing(index, frame, recorded, camera, video))
        for index, frame in iter_frames(video, segment["start"], segment["end"], stride)
    )
    if snakemake.input.get("fov_mask"):
        raw_mask = read_fov_mask(snakemake.input.fov_mask, recorded, camera)
    else:
        frames = list(frames)
        raw_mask = raw_fov_mask((frame for _, frame in frames), options.mask_threshold)
        check_field_of_view(
            raw_mask,
            f"{video} (pixels above undistort.mask_threshold {options.mask_threshold})",
            "is the video this dark? lower mask_threshold or give the camera a fov_mask",
        )
    count = write_undistorted(
        snakemake.output[0], frames, camera, raw_mask, options.mask_erosion_px
    )
    logging.info(
        "%s: %d frames undistorted at %dx%d (recorded %dx%d), field of view %.1f %%",
        video,
        count,
        camera.width,
        camera.height,
        recorded.width,
        recorded.height,
        100 * raw_mask.mean(),
    )
