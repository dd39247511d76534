$schema: "https://json-schema.org/draft/2020-12/schema"
title: the camera sheet (workflow/schemas/cameras.schema.yaml, docs/data-formats.md)
description: >
  The camera sheet: one row per endoscope camera, described either by a checkerboard recording
  (calibration, with that camera's board_columns, board_rows and square_mm) or by a known
  intrinsics file (intrinsics), never both; optionally with a field-of-view mask. Read by
  endodepth.sheets.read_sheet.
type: object
additionalProperties: false
required: [camera]
dependentRequired:
  calibration: [board_columns, board_rows, square_mm]
properties:
  camera:
    type: string
    pattern: "^[A-Za-z0-9_-]+$"
    description: Unique id of the camera (used in paths; the video sheet's camera column names it).
  calibration:
    type: string
    description: Checkerboard recording of this camera, a video file or a folder of numbered photos.
  board_columns:
    type: integer
    minimum: 2
    description: Inner corners of the camera's checkerboard along its rows (columns), as OpenCV counts them.
  board_rows:
    type: integer
    minimum: 2
    description: Inner corners of the camera's checkerboard along its columns (rows).
  square_mm:
    type: number
    exclusiveMinimum: 0
    description: Side of one checkerboard square in millimetres.
  intrinsics:
    type: string
    description: Known intrinsics file (YAML or JSON; width, height, fx, fy, cx, cy, distortion; docs/data-formats.md).
  fov_mask:
    type: string
    description: Optional field-of-view mask image of the recorded frames (the frames' size; inside where the gray value is not 0 and at least half the mask's largest value, so 0/255, 0/1 and JPEG masks work; a field of view under 5 % of the frame is an error; docs/data-formats.md), used instead of the mask computed from the video.
  processing_width:
    type: integer
    minimum: 16
    description: Optional width (pixels) this camera's frames are resized to before undistortion, the height scaled alike (fx' = fx s, cx' = (cx + 0.5) s - 0.5); SfM, the training data and inference work at this size. Empty takes the config's undistort.processing_width (null there, as recorded).
  first_octave:
    type: integer
    minimum: -1
    description: Optional SfM option of this camera's videos (empty takes the config's sfm.first_octave); -1 runs SIFT on the doubled image, which finds the many small features of real mucosa, 0 on the image as it is.
  clahe_clip_limit:
    type: number
    minimum: 0
    description: Optional SfM option of this camera's videos (empty takes the config's sfm.clahe_clip_limit); contrast normalisation before SIFT, 0 for none.
  max_image_size:
    type: integer
    minimum: 64
    description: Optional SfM option of this camera's videos (empty takes the config's sfm.max_image_size); SIFT runs on frames downscaled to this longer side.
  peak_threshold:
    type: number
    exclusiveMinimum: 0
    description: Optional SfM option of this camera's videos (empty takes the config's sfm.peak_threshold); SIFT's contrast threshold.
