$schema: "https://json-schema.org/draft/2020-12/schema"
title: the video sheet (workflow/schemas/videos.schema.yaml, docs/data-formats.md)
description: >
  The video sheet: one row per endoscopic video. Adding a row is how a new video enters
  the pipeline; only that video's chain runs. Read by endodepth.sheets.read_sheet.
type: object
additionalProperties: false
required: [video, patient, camera, video_file]
properties:
  video:
    type: string
    pattern: "^[A-Za-z0-9_-]+$"
    description: Unique id of the video (used in paths, letters, digits, _ and - only).
  patient:
    type: string
    pattern: "^[A-Za-z0-9_-]+$"
    description: Patient or subject the video belongs to (folds leave one patient out).
  camera:
    type: string
    pattern: "^[A-Za-z0-9_-]+$"
    description: Endoscope camera id, a row of the camera sheet (config key `cameras`).
  video_file:
    type: string
    description: The endoscopic video, a video file or a folder of numbered frames (.png/.jpg, taken in the order of the number in their names).
  start:
    type: integer
    minimum: 0
    default: 0
    description: First frame taken (inclusive), a source index (position in a video file from 0; the number in the name in a frame folder).
  end:
    type: integer
    minimum: 1
    description: Frames up to this source index are taken (exclusive); empty, to the last frame.
  stride:
    type: integer
    minimum: 1
    default: 1
    description: Every stride-th frame of the segment from start is taken.
  role:
    type: string
    enum: [train, development, inference]
    default: train
    description: train, in a fold's training or validation set unless it is its test patient's; development, a development subject (docs/protocol.md), never trained or validated on by a fold, tested only in its own development fold and by the tuning benches; inference, never trained or validated on (only the test set of its patient's fold, or no fold).
  ct_surface:
    type: string
    description: Optional CT surface model of the patient (mesh, millimetres).
  landmarks:
    type: string
    description: Optional landmark table (frame, u, v, x_mm, y_mm, z_mm) for the CT-based evaluation.
  truth:
    type: string
    description: Optional ground-truth folder (synthetic data only), used for evaluation only.
