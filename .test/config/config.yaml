# The test configuration: the whole chain (synthesis, calibration, SfM, training, evaluation,
# report) in a few minutes on 2 cores, run from the repository root with
#   snakemake --cores 2 --directory .test
# Three synthetic subjects of 40 frames (rule `synthesize`): p1 to train on, c1 to validate on,
# p3 to test (fold p3); a small network trained for 2 epochs of 16 pairs. The keys below are
# those that differ from the schema's defaults (workflow/schemas/config.schema.yaml documents
# every key); a section given empty takes the defaults of all its keys.
videos: config/videos.tsv
cameras: config/cameras.tsv
folds:
  test: [p3]
  validation: [c1]
synthetic:
  frames: 40
  calibration_frames: 30
  landmark_frames: 3
  board: {}
  endoscope: {}
  light: {}
  tissue: {}
calibration: {}
undistort: {}
sfm: {}  # the cameras' first_octave 0 (rendered texture) is in the camera sheet, as in config/
filter_points: {}
visibility: {}
sparse_data:
  height: 64
  width: 96
model:
  first_channels: 16
  down_layers: [1, 1, 1, 1, 1]
  bottleneck_layers: 1
  up_layers: [1, 1, 1, 1, 1]
  output: disparity
training:
  epochs: 2
  pairs_per_epoch: 16
  validation_pairs: 8
  lambda_2_switch_epoch: 1
  optimizer: adam
  lr_min: 2.0e-5
  lr_max: 2.0e-4
  lr_half_cycle_steps: 40
  grad_clip_norm: 1.0
  num_workers: 1
methods:  # as in config/config.yaml
  sfl+dcl: {}
  sfl:
    training: {lambda_2_before: 0.0, lambda_2_after: 0.0}
  photometric-l1:
    training:
      objective: photometric
      ssim_weight: 0.0
      smoothness: second_order
      optimizer: adam
      lr_min: 1.0e-4
      lr_max: 2.0e-4
      frame_interval: [1, 2]
    model: {output: disparity}
  photometric-ssim:
    training:
      objective: photometric
      ssim_weight: 0.85
      smoothness: edge_aware
      optimizer: adam
      lr_min: 1.0e-4
      lr_max: 2.0e-4
      frame_interval: [1, 2]
    model: {output: disparity}
study:
  folds: [p3]
  methods: [sfl+dcl, photometric-ssim]
  seeds: {sfl+dcl: 2}
  comparisons: [[sfl+dcl, photometric-ssim]]
  figure_fold: p3
  scaling: depth_scaling
evaluation:
  prediction: {}
  dense_truth: {}
  ct:
    n_points: 500
  fusion: {}
inference: {}
imlop: {}
