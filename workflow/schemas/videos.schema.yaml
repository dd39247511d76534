$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  The video sheet: one row per endoscopic video. Adding a row is how a new video enters
  the pipeline; only that video's chain runs.
type: object
additionalProperties: false
required: [video, patient, camera, calibration_video, video_file]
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
    description: Endoscope camera id; videos of one camera share one calibration.
  calibration_video:
    type: string
    description: Checkerboard video filmed with this camera.
  video_file:
    type: string
    description: The endoscopic video.
  ct_surface:
    type: string
    description: Optional CT surface model of the patient (mesh, millimetres).
  landmarks:
    type: string
    description: Optional landmark table (frame, u, v, x_mm, y_mm, z_mm) for the CT-based evaluation.
  truth:
    type: string
    description: Optional ground-truth folder (synthetic data only), used for evaluation only.
