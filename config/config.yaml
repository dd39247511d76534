# Default configuration: the embedded synthetic dataset, sized for a 2-core CPU.
# Every key is documented in workflow/schemas/config.schema.yaml.
videos: config/videos.tsv
cameras: config/cameras.tsv

folds:
  test: [patient4]
  validation: [cadaver1]

synthetic:
  seed: 20190101
  frames: 100
  width: 320
  height: 288
  fps: 25.0
  mean_step_mm: 0.15
  calibration_frames: 48
  landmark_frames: 20
  landmarks_per_frame: 4
  landmark_pixel_noise_px: 1.5
  landmark_surface_noise_mm: 0.5
  landmark_max_depth_ratio: 2.5
  board:
    inner_corners: [9, 6]
    square_mm: 2.0
  anatomy: sinus
  endoscope:
    focal_px: [150.0, 172.0]
    k1: [-0.34, -0.22]
    fov_radius: [0.44, 0.48]
  light:
    emission_exponent: 1.5
    specular: 0.6
    shininess: 30.0
    vignetting: 0.35
    exposure_target: 0.55
  tissue:
    mucosa_rgb: [0.86, 0.52, 0.46]
    vessels_per_cm2: 28.0
  # Development subjects (role development in the video sheet; docs/protocol.md): dev1, dev2
  # and dev4 (long) look like the test patients, dev3 is deliberately unlike them: another frame size, a wider
  # and more distorted lens whose view is cut by the frame, a colon-like anatomy, a narrower
  # beam with stronger highlights, paler tissue with fewer vessels.
  subjects:
    dev3:
      width: 400
      height: 320
      anatomy: colon
      endoscope: {focal_px: [112.0, 128.0], k1: [-0.42, -0.34], fov_radius: [0.52, 0.56]}
      light: {emission_exponent: 3.0, specular: 1.0, shininess: 60.0, vignetting: 0.5, exposure_target: 0.45}
      tissue: {mucosa_rgb: [0.92, 0.64, 0.52], vessels_per_cm2: 12.0}
    dev4:  # a long video (400 frames) for the speed of the whole chain on one video
      frames: 400

calibration:
  detector: classic
  frame_step: 1
  min_views: 8
  max_views: 40
  fix_k3: true
  fix_tangential: false

undistort:
  frame_step: 1
  mask_threshold: 12
  mask_erosion_px: 3
  processing_width: null

sfm:
  max_image_size: 720
  clahe_clip_limit: 2.0
  peak_threshold: 0.002
  max_num_features: 4096
  first_octave: -1  # per camera in the camera sheet: 0 for the embedded endoscopes' rendered texture
  mask_margin_px: 5
  overlap: 10
  quadratic_overlap: true
  min_num_matches: 15
  mapper: global
  tracks_per_view: 150
  seed: 0
  deterministic: true
  retries: [{mapper: incremental}]
  min_registered_fraction: 0.95
  max_reprojection_error_px: 1.0
  min_mean_track_length: 4.0
  min_frame_observations: 30
  max_frame_error_px: 2.0
  max_step_ratio: 10.0
  min_jump_shared_fraction: 0.25
  fail_registered_fraction: 0.5
  on_quality_failure: warn
  min_segment_frames: 10

filter_points:
  methods: [statistical, triangulation_angle]
  neighbours: 20
  std_ratio: 2.0
  keep_fraction: 0.99
  min_triangulation_parallax_px: 14.0

visibility:
  range: 30

sparse_data:
  height: 96
  width: 128
  soft_mask: soft
  count: track

# CPU-sized FC-DenseNet (paper and authors' code: first_channels 48, growth 12, 5 x 4 layers,
# bottleneck 4; see config/paper.yaml); growth 8 chosen on the development folds
# (docs/decisions/019-training-defaults-on-development-data.md). Output `disparity` (depth
# 1 / (0.01 + 9.99 sigmoid), between 0.1 and 100): the paper's linear output and the authors' `abs` let a pixel's depth
# reach zero, where the Depth Scaling ratio of eq. 6 explodes; with SGD, clipping at norm 1 kept
# `abs` stable, with Adam (whose steps clipping does not bound) a fold's training diverged
# on a CPU without bf16 (docs/decisions/001-output-activation.md).
model:
  first_channels: 32
  growth: 8
  down_layers: [2, 2, 2, 2, 2]
  bottleneck_layers: 2
  up_layers: [2, 2, 2, 2, 2]
  output: disparity

# Sized for 2 CPU cores (paper values: config/paper.yaml): Adam instead of the paper's SGD, 10
# epochs instead of 30, chosen on the validation subject (docs/decisions/015-adam-10-epochs.md).
training:
  seed: 0
  objective: sparse_flow
  device: auto
  epochs: 10
  pairs_per_epoch: 256
  validation_pairs: 64
  batch_size: 8
  frame_interval: [5, 30]
  min_points: 10
  augment: true
  lambda_1: 20.0
  lambda_2_before: 0.1
  lambda_2_after: 5.0
  lambda_2_switch_epoch: 3
  consistency: paper
  depth_scaling_epsilon: 1.0e-8
  depth_scaling_min_relative_depth: null
  warp_mask_threshold: 0.9
  ssim_weight: 0.85
  auto_mask: false
  min_reprojection: false
  smoothness: edge_aware
  smoothness_weight: 1.0e-3
  optimizer: adam
  lr_min: 2.0e-5
  lr_max: 2.0e-4
  lr_half_cycle_steps: 40
  momentum: 0.9
  grad_clip_norm: 10.0  # the authors' value; chosen on the development folds (decision 019)
  channels_last: true
  autocast: auto
  batch_parts: 1  # null: one part per thread on a CPU: faster, a little less accurate (docs/throughput.md)
  num_workers: 1
  log_every_s: 30

# The methods of the paper's studies (docs/training.md, "Methods"): each replaces these keys of
# `training` and `model`, with the same number of pairs and epochs. sfl+dcl (the paper's) writes
# results/fold_{p}/, any other results/fold_{p}/{method}/ (and a study's runs
# results/<study>/fold_{p}/[{method}/][seed{k}/]). The photometric baselines train with Adam and
# predict a sigmoid disparity, as their authors did, on frames 1-2 apart; their learning rate
# and frame interval were chosen on the validation subject (docs/decisions/009-photometric-baselines.md).
methods:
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

# `snakemake --cores 2 study`: the study of the test patients (docs/protocol.md): every method
# on every fold, the ablation with three seeds, all its own runs on one thread each
# (results/study/); the comparisons are its claims, corrected together with Holm.
study:
  name: study
  train_threads: 1
  folds: [patient1, patient2, patient3, patient4, patient5]
  methods: [sfl+dcl, sfl, photometric-l1]  # the better photometric baseline (decision 019)
  seeds: {sfl+dcl: 3, sfl: 3}
  comparisons: [[sfl+dcl, sfl], [sfl+dcl, photometric-l1]]
  figure_fold: patient4
  scaling: depth_scaling

evaluation:
  prediction:
    batch_size: 8
    epsilon: 1.0e-8
    min_relative_depth: null
  dense_truth:
    max_depth_mm: null
  ct:
    n_points: 3000
    landmark_tolerance_mm: 5.0
    landmark_leave_one_out: true
    seed: 0
  fusion:  # docs/evaluation.md, section 7; d = the video's median sparse SfM depth
    scaling: global
    voxel_divisor: 32.0
    truncation_voxels: 4.0
    max_depth_ratio: 2.0
    min_weight: 3.0
    min_frames: 10
    completeness_mm: 1.0
    n_points: 5000
    viewed_spacing_mm: 0.25
    seed: 0

inference:
  batch_size: 8
  height: null  # null: sparse_data.height, the training resolution
  width: null
  point_clouds: false
  preview_height: 256
  preview_fps: 10.0

imlop:
  theta_max_deg: 15.0
  scale_bound: 0.25
  translation_bound_mm: 5.0
  max_iterations: 100
  outlier_chi2: 14.16
  outlier_angle_sd: 3.0
  min_sigma_mm: 0.01
  max_kappa: 100000.0
  displacement_tol: 0.02
  converged_iterations: 2
  m_step_rounds: 3
  max_extrapolation: 10.0
  match_neighbours: 16
