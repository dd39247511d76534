$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  Workflow configuration. Each stage owns one section; a rule receives only its own
  section through `params:`, so changing a key reruns that stage and what follows.
type: object
additionalProperties: false
required: [videos, cameras, folds]
properties:
  videos:
    type: string
    description: Path of the video sheet (TSV, see workflow/schemas/videos.schema.yaml).
  cameras:
    type: string
    description: Path of the camera sheet (TSV, see workflow/schemas/cameras.schema.yaml).
  folds:
    type: object
    additionalProperties: false
    required: [test, validation]
    description: Leave-one-patient-out folds.
    properties:
      test:
        type: array
        items: {type: string}
        description: Test patients; each gives a fold `results/fold_{patient}/`. Empty for a configuration without training (training data and inference only).
      validation:
        type: array
        items: {type: string}
        description: Validation subjects (never trained on, never tested); model selection uses their loss. Needed when `test` names a patient.
  synthetic:
    type: object
    additionalProperties: false
    description: Embedded synthetic dataset generator (rule `synthesize`).
    properties:
      seed:
        type: integer
        default: 20190101
        description: Base seed; each subject derives its own seed from it and its name.
      frames:
        type: integer
        minimum: 24
        default: 100
        description: Frames of each synthetic endoscopic video.
      width:
        type: integer
        minimum: 64
        default: 320
        description: Frame width in pixels (the endoscope's focal length scales with it).
      height:
        type: integer
        minimum: 64
        default: 288
        description: Frame height in pixels.
      fps:
        type: number
        exclusiveMinimum: 0
        default: 25.0
        description: Frame rate written into video.mp4 and calibration.mp4 (metadata only).
      mean_step_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.15
        description: Mean forward travel of the endoscope per frame along the passage (mm); the speed varies about it.
      calibration_frames:
        type: integer
        minimum: 8
        default: 48
        description: Frames (one checkerboard pose each) of each calibration video.
      landmark_frames:
        type: integer
        minimum: 1
        default: 20
        description: Evaluation frames with landmarks, spread evenly over the video.
      landmarks_per_frame:
        type: integer
        minimum: 1
        default: 4
        description: Landmarks picked in each evaluation frame.
      landmark_pixel_noise_px:
        type: number
        minimum: 0
        default: 1.5
        description: Standard deviation (pixels, per axis) of the simulated click on the video frame.
      landmark_surface_noise_mm:
        type: number
        minimum: 0
        default: 0.5
        description: Standard deviation (mm, per tangent axis) of the simulated pick on the CT surface.
      landmark_max_depth_ratio:
        type: number
        minimum: 1
        default: 2.5
        description: Landmarks lie on near, well-lit tissue, at most this many times the frame's median true depth deep.
      board:
        type: object
        description: Checkerboard of the synthetic cameras' calibration videos (the camera sheet names the same board for them).
        additionalProperties: false
        properties:
          inner_corners:
            type: array
            items: {type: integer, minimum: 2}
            minItems: 2
            maxItems: 2
            default: [9, 6]
            description: Inner corners of the checkerboard (columns, rows), as OpenCV counts them.
          square_mm:
            type: number
            exclusiveMinimum: 0
            default: 2.0
            description: Side of one square in millimetres.
      anatomy:
        type: string
        enum: [sinus, colon]
        default: sinus
        description: Kind of cavity; sinus (a narrow, elliptic passage with folds and bumps, the test patients' kind) or colon (a wider rounded-triangular tube with regular haustral folds).
      endoscope:
        type: object
        additionalProperties: false
        description: Ranges each subject's endoscope is drawn from.
        properties:
          focal_px:
            type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 2
            maxItems: 2
            default: [150.0, 172.0]
            description: Focal length range (pixels at a frame width of 320, scaled with the width); the default gives about 100-110 degrees of view.
          k1:
            type: array
            items: {type: number, maximum: 0}
            minItems: 2
            maxItems: 2
            default: [-0.34, -0.22]
            description: Range of the radial distortion coefficient k1 (barrel; k2 follows so that the distortion stays monotonic).
          fov_radius:
            type: array
            items: {type: number, exclusiveMinimum: 0}
            minItems: 2
            maxItems: 2
            default: [0.44, 0.48]
            description: Range of the field-of-view circle's radius as a fraction of the frame width; above half the height the circle is cut by the frame's top and bottom.
      light:
        type: object
        additionalProperties: false
        description: The light at the endoscope's tip and the sensor's exposure.
        properties:
          emission_exponent:
            type: number
            minimum: 0
            default: 1.5
            description: Exponent m of the light's cos^m beam profile around the optical axis (larger is a narrower beam).
          specular:
            type: number
            minimum: 0
            default: 0.6
            description: Strength of the wet-tissue highlight.
          shininess:
            type: number
            exclusiveMinimum: 0
            default: 30.0
            description: Blinn-Phong exponent of the highlight.
          vignetting:
            type: number
            minimum: 0
            maximum: 1
            default: 0.35
            description: Relative loss of the signal at the edge of the field of view.
          exposure_target:
            type: number
            exclusiveMinimum: 0
            maximum: 1
            default: 0.55
            description: Auto exposure puts the 90th percentile of the view's luminance at this level.
      tissue:
        type: object
        additionalProperties: false
        description: The mucosa's texture.
        properties:
          mucosa_rgb:
            type: array
            items: {type: number, minimum: 0, maximum: 1}
            minItems: 3
            maxItems: 3
            default: [0.86, 0.52, 0.46]
            description: Linear RGB albedo of the mucosa.
          vessels_per_cm2:
            type: number
            minimum: 0
            default: 28.0
            description: Vessels started per square centimetre of tissue (their branches come on top).
      subjects:
        type: object
        default: {}
        description: Per-subject looks, by subject name; each entry replaces these keys of this section for that subject (nested sections key by key), e.g. a development subject with another camera and anatomy.
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            frames: {type: integer, minimum: 24}
            mean_step_mm: {type: number, exclusiveMinimum: 0}
            width: {type: integer, minimum: 64}
            height: {type: integer, minimum: 64}
            anatomy: {type: string, enum: [sinus, colon]}
            endoscope:
              type: object
              additionalProperties: false
              properties:
                focal_px: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2}
                k1: {type: array, items: {type: number, maximum: 0}, minItems: 2, maxItems: 2}
                fov_radius: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2}
            light:
              type: object
              additionalProperties: false
              properties:
                emission_exponent: {type: number, minimum: 0}
                specular: {type: number, minimum: 0}
                shininess: {type: number, exclusiveMinimum: 0}
                vignetting: {type: number, minimum: 0, maximum: 1}
                exposure_target: {type: number, exclusiveMinimum: 0, maximum: 1}
            tissue:
              type: object
              additionalProperties: false
              properties:
                mucosa_rgb: {type: array, items: {type: number, minimum: 0, maximum: 1}, minItems: 3, maxItems: 3}
                vessels_per_cm2: {type: number, minimum: 0}
  calibration:
    type: object
    additionalProperties: false
    description: Checkerboard calibration of each endoscope camera of the camera sheet that has a calibration recording (rule `calibrate`; each camera's board is in the camera sheet).
    properties:
      detector:
        type: string
        enum: [classic, sb]
        default: classic
        description: Board detector; classic = cv2.findChessboardCorners + cv2.cornerSubPix (most accurate on the synthetic boards), sb = cv2.findChessboardCornersSB in accuracy mode (better on the real capsule photos).
      frame_step:
        type: integer
        minimum: 1
        default: 1
        description: Search the board in every n-th frame of the calibration recording.
      min_views:
        type: integer
        minimum: 3
        default: 8
        description: Fewest frames with a found board; fewer stop the camera's job with an error.
      max_views:
        type: integer
        minimum: 3
        default: 40
        description: Most views entering cv2.calibrateCamera, evenly spread over the found boards.
      fix_k3:
        type: boolean
        default: true
        description: Keep the sixth-order radial coefficient k3 at 0.
      fix_tangential:
        type: boolean
        default: false
        description: Keep the tangential coefficients p1, p2 at 0.
  undistort:
    type: object
    additionalProperties: false
    description: Undistortion and field-of-view mask (rule `undistort`).
    properties:
      frame_step:
        type: integer
        minimum: 1
        default: 1
        description: Keep every n-th frame of the video (image names keep the frame index).
      mask_threshold:
        type: integer
        minimum: 0
        maximum: 254
        default: 12
        description: A raw pixel is in the field of view when its brightest grey value over the video exceeds this.
      mask_erosion_px:
        type: integer
        minimum: 0
        default: 3
        description: Erosion radius (pixels, undistorted image) of the field-of-view mask.
      processing_width:
        type: [integer, "null"]
        minimum: 16
        default: null
        description: Width (pixels) the frames are resized to before undistortion, the height scaled alike (cv2.resize INTER_AREA; fx' = fx s, cx' = (cx + 0.5) s - 0.5); SfM and the training data work at this size. null, as recorded. A camera sheet row's processing_width replaces it for that camera's videos.
  sfm:
    type: object
    additionalProperties: false
    description: COLMAP structure from motion through pycolmap (rule `sfm`).
    properties:
      max_image_size:
        type: integer
        minimum: 100
        default: 720
        description: Frames whose longer side exceeds this are downscaled for SIFT (COLMAP scales the keypoints back to the frame); the model keeps the frames' camera. 720 registered the 35 real 1920x1080 frames in one model with the camera path error of 960 (0.64 against 0.67 %) in 61 % of its time (docs/training-data.md); the synthetic frames are smaller.
      clahe_clip_limit:
        type: number
        minimum: 0
        default: 2.0
        description: CLAHE (OpenCV, 8 x 8 tiles) on the lightness channel of the frames before SIFT, with this clip limit; 0 turns it off. 2 gave more points on real and synthetic frames (docs/training-data.md).
      peak_threshold:
        type: number
        exclusiveMinimum: 0
        default: 0.002
        description: SIFT peak threshold (COLMAP default 0.0067; lower finds more features on low-contrast tissue; docs/training-data.md).
      max_num_features:
        type: integer
        minimum: 100
        default: 4096
        description: Most SIFT features per frame.
      first_octave:
        type: integer
        minimum: -1
        default: -1
        description: First SIFT octave; -1 doubles the image first, 0 does not. On real sinus frames at octave 0 SIFT found a quarter of the features (537 against 2110 per frame; at 480 px 119 against 451), so -1 is the default; the embedded synthetic endoscopes set 0 in their camera sheet rows (their richly textured frames, 625-705 per frame at octave 0, several times faster; docs/decisions/018-sfm-defaults-on-development-data.md). A camera sheet row's first_octave replaces this value for that camera.
      mask_margin_px:
        type: integer
        minimum: 0
        default: 5
        description: Features are kept this many pixels inside the field-of-view mask, so that reprojected points (COLMAP keeps reprojection errors up to 4 px) stay inside it.
      overlap:
        type: integer
        minimum: 1
        default: 10
        description: Sequential matching pairs each frame with the frames 1 to `overlap` later; with `quadratic_overlap`, with the frames 1, 2, 4, ..., 2^(overlap - 1) later instead (pycolmap 4.2.1).
      quadratic_overlap:
        type: boolean
        default: true
        description: Match at the distances 1, 2, 4, ..., 2^(overlap - 1) instead of 1 to `overlap` (pycolmap 4.2.1 replaces the linear neighbours; 100 frames with overlap 10 give 573 pairs at distances 1 to 64).
      min_num_matches:
        type: integer
        minimum: 5
        default: 15
        description: Fewest verified matches for a frame pair to enter mapping.
      mapper:
        type: string
        enum: [incremental, global]
        default: global
        description: incremental is COLMAP's incremental mapper; global is GLOMAP's global mapper (rotation averaging, global positioning, one bundle adjustment), through pycolmap.global_mapping. The intrinsics stay fixed in both.
      tracks_per_view:
        type: [integer, "null"]
        minimum: 1
        default: 150
        description: Global mapper only. Global positioning and bundle adjustment use the longest tracks until every frame is in this many (GLOMAP's track_required_tracks_per_view); retriangulation then adds the other points. null uses every track (2.6x slower mapping on the validation video, docs/training-data.md).
      seed:
        type: integer
        minimum: 0
        default: 0
        description: Random seed of matching's verification and of mapping.
      deterministic:
        type: boolean
        default: true
        description: Run feature extraction, matching and mapping on one thread so that the same video always gives the same model (with more threads COLMAP's results vary from run to run); false uses the rule's threads (see bench/sfm_determinism.py for the price).
      retries:
        type: array
        default: [{mapper: incremental}]
        description: Mapping attempts after the first, in order, while the checked model fails the quality checks below; each sets some of mapper, tracks_per_view, min_num_matches, seed and maps the same matches again. In the deterministic mode a retry with the same mapping options as an earlier attempt is left out (it would give the same model); empty for no retry.
        items:
          type: object
          additionalProperties: false
          minProperties: 1
          properties:
            mapper: {type: string, enum: [incremental, global]}
            tracks_per_view: {type: [integer, "null"], minimum: 1}
            min_num_matches: {type: integer, minimum: 1}
            seed: {type: integer, minimum: 0}
      min_registered_fraction:
        type: number
        minimum: 0
        maximum: 1
        default: 0.95
        description: Quality check, fewest registered frames as a fraction of the video's frames.
      max_reprojection_error_px:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        description: Quality check, largest mean reprojection error (pixels).
      min_mean_track_length:
        type: number
        minimum: 0
        default: 4.0
        description: Quality check, shortest mean track length (observations per point).
      min_frame_observations:
        type: integer
        minimum: 0
        default: 30
        description: Frame check, a registered frame observing fewer 3D points leaves the model (COLMAP registers a frame from 30 inliers).
      max_frame_error_px:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        description: Frame check, a registered frame whose observations reproject with a larger mean error (pixels of the image SIFT ran on) leaves the model.
      max_step_ratio:
        type: number
        exclusiveMinimum: 1
        default: 10.0
        description: Frame check, a camera step between consecutive registered frames longer than this times the median step is a jump; the model is cut there unless the frames on either side share min_jump_shared_fraction of their points (fast motion).
      min_jump_shared_fraction:
        type: number
        minimum: 0
        maximum: 1
        default: 0.25
        description: Frame check, the two frames around a jump must observe at least this fraction of the points of the one that observes fewer in common for the jump to count as motion (consecutive frames of a good model share two thirds or more); with fewer the model is cut at the jump.
      fail_registered_fraction:
        type: number
        minimum: 0
        maximum: 1
        default: 0.5
        description: The video's job fails when its SfM segments (the chosen model and those kept by min_segment_frames) register fewer frames than this fraction.
      on_quality_failure:
        type: string
        enum: [warn, stop]
        default: warn
        description: When even the chosen model fails the quality checks above, warn (log and the report's SfM table show its problems) and go on with it, or stop the video's job with the reason.
      min_segment_frames:
        type: integer
        minimum: 2
        default: 10
        description: A piece of a model (the frames between the model's cuts, or a whole model when COLMAP splits the video into several) with at least this many frames that pass the frame checks is kept as an SfM segment (its own world frame and scale; training pairs stay within a segment); shorter pieces are dropped. Set it above the video's length to keep the chosen piece only.
  filter_points:
    type: object
    additionalProperties: false
    description: Outlier filtering of the sparse cloud (rule `filter_points`).
    properties:
      methods:
        type: array
        items: {type: string, enum: [statistical, photometric, triangulation_angle]}
        uniqueItems: true
        default: [statistical, triangulation_angle]
        description: Filters whose inlier flags are ANDed; statistical = Open3D statistical outlier removal, photometric = the authors' inverse-square brightness test, triangulation_angle = points seen under a too small angle.
      neighbours:
        type: integer
        minimum: 1
        default: 20
        description: Statistical filter, neighbours of the mean-distance statistic.
      std_ratio:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        description: Statistical filter, outlier above mean + std_ratio standard deviations.
      keep_fraction:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.99
        description: Photometric filter, fraction of a frame's points held by the window around the histogram mode.
      min_triangulation_parallax_px:
        type: number
        minimum: 0
        default: 14.0
        description: Triangulation-angle filter, a point is an outlier when its parallax (the largest angle between two of its viewing rays, in radians, times the focal length in pixels) is smaller. Its relative depth error is about the keypoint noise over the parallax, at any resolution (14 px is 4.7-5.3 degrees on the 152-171 px undistorted synthetic cameras, 1.2 degrees on 677-px real frames). The smallest whole-pixel limit at which every synthetic video meets the training-data bars (docs/training-data.md).
  visibility:
    type: object
    additionalProperties: false
    description: Visibility smoothing over registered frames (rule `smooth_visibility`).
    properties:
      range:
        type: integer
        minimum: 0
        default: 30
        description: A point seen in registered frame j counts as visible in registered frames j - range .. j + range - 1 (paper, 30).
  sparse_data:
    type: object
    additionalProperties: false
    description: Crop, downsample and sparse-form training data (rule `sparse_data`).
    properties:
      height:
        type: integer
        minimum: 32
        multipleOf: 32
        default: 96
        description: Training image height (pixels, a multiple of 32).
      width:
        type: integer
        minimum: 32
        multipleOf: 32
        default: 128
        description: Training image width (pixels, a multiple of 32).
      soft_mask:
        type: string
        enum: [soft, binary]
        default: soft
        description: Point weights of the sparse soft mask; soft = 1 - exp(-n / sigma) (paper eq. 5), binary = 1 (the authors' final code).
      count:
        type: string
        enum: [track, smoothed]
        default: track
        description: n of eq. 5, the frames SfM triangulated the point from (track) or the frames it is visible in after smoothing (smoothed); sigma is the mean of n.
  model:
    type: object
    additionalProperties: false
    description: The monocular depth network (FC-DenseNet, src/endodepth/learning/model.py, docs/training.md).
    properties:
      first_channels:
        type: integer
        minimum: 1
        default: 48
        description: Channels of the first 3x3 convolution (paper and authors' code, 48).
      growth:
        type: integer
        minimum: 1
        default: 12
        description: Growth rate, the feature maps each BN-ReLU-Conv3x3 layer adds (paper, 12).
      down_layers:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 1
        default: [4, 4, 4, 4, 4]
        description: Layers of each dense block of the down path; H and W must be multiples of 2 ** (number of blocks).
      bottleneck_layers:
        type: integer
        minimum: 1
        default: 4
        description: Layers of the bottleneck dense block (authors' code 4; 15 would be FC-DenseNet67-like).
      up_layers:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 1
        default: [4, 4, 4, 4, 4]
        description: Layers of each dense block of the up path (as many blocks as down_layers).
      output:
        type: string
        enum: [linear, abs, disparity]
        default: linear
        description: Final activation, linear (paper), abs (authors' code) or disparity (the photometric baselines' sigmoid disparity, depth 1 / (0.01 + 9.99 sigmoid(x)), as monodepth2's 0.1 to 100).
  training:
    type: object
    additionalProperties: false
    description: Siamese training per fold (rule `train`, src/endodepth/learning/training.py, docs/training.md).
    properties:
      seed:
        type: integer
        default: 0
        description: Seed of the weights, the pair sampling and the augmentation; a fixed seed gives the same weights on a CPU.
      objective:
        type: string
        enum: [sparse_flow, photometric]
        default: sparse_flow
        description: What training minimises. sparse_flow is the paper's SFL + DCL (eq. 12); photometric the baselines' photometric warping loss with a pose network and the smoothness loss (src/endodepth/learning/objectives.py, docs/training.md "Methods").
      device:
        type: string
        default: auto
        description: Torch device; auto picks CUDA when present, else the CPU. Also sets the rule's gpu resource (0 for cpu).
      epochs:
        type: integer
        minimum: 1
        default: 80
        description: Number of epochs (paper, 80). May be raised to continue a finished run.
      pairs_per_epoch:
        type: integer
        minimum: 1
        default: 2000
        description: Randomly sampled training pairs per epoch (authors' code, 2000).
      validation_pairs:
        type: integer
        minimum: 1
        default: 200
        description: Fixed pairs of the validation subjects scored after each epoch (no augmentation).
      batch_size:
        type: integer
        minimum: 1
        default: 8
        description: Pairs per optimizer step (paper, 8).
      frame_interval:
        type: array
        items: {type: integer, minimum: 1}
        minItems: 2
        maxItems: 2
        default: [5, 30]
        description: Allowed |j - k| of a pair in registered frames, inclusive (paper, [5, 30]).
      min_points:
        type: integer
        minimum: 1
        default: 10
        description: Frames with fewer sparse points are never used in a pair.
      augment:
        type: boolean
        default: true
        description: Photometric augmentation of each training frame (brightness, contrast, gamma, HSV, blur, JPEG, noise).
      lambda_1:
        type: number
        minimum: 0
        default: 20.0
        description: Weight of the sparse flow loss in eq. 12 (paper, 20).
      lambda_2_before:
        type: number
        minimum: 0
        default: 0.1
        description: Weight of the depth consistency loss before lambda_2_switch_epoch (paper, 0.1).
      lambda_2_after:
        type: number
        minimum: 0
        default: 5.0
        description: Weight of the depth consistency loss from lambda_2_switch_epoch on (paper, 5); also weighs the validation loss in every epoch.
      lambda_2_switch_epoch:
        type: integer
        minimum: 0
        default: 20
        description: First epoch (counting from 0) with lambda_2_after (paper, 20).
      consistency:
        type: string
        enum: [paper, points_l1]
        default: paper
        description: Depth consistency loss, the paper's normalised squared depth difference (eq. 11) or the authors' code's L1 on 3D points.
      depth_scaling_epsilon:
        type: number
        minimum: 0
        default: 1.0e-8
        description: Epsilon of the depth scaling layer (eq. 6, paper 1e-8); also guards the losses' divisions.
      depth_scaling_min_relative_depth:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 1
        default: null
        description: Shallow-point filter of the depth scaling layer; null (paper) lets every sparse point set the scale, a fraction (authors' code, 0.5) only the sparse points deeper than this fraction of the frame's mean sparse depth.
      warp_mask_threshold:
        type: number
        minimum: 0
        maximum: 1
        default: 0.9
        description: A warped pixel is valid (W_{j,k}) when the bilinearly sampled field-of-view mask of the other frame is at least this (authors' code, 0.9).
      ssim_weight:
        type: number
        minimum: 0
        maximum: 1
        default: 0.85
        description: Photometric objective only. Weight alpha of the SSIM term in alpha (1 - SSIM) / 2 + (1 - alpha) L1 (Yin et al. 2018 and monodepth2, 0.85); 0 is Zhou et al.'s L1.
      auto_mask:
        type: boolean
        default: false
        description: Photometric objective only. monodepth2's auto-masking, pixels where the unwarped source frame matches the target better than the warped one are left out.
      min_reprojection:
        type: boolean
        default: false
        description: Photometric objective only. monodepth2's minimum reprojection, frame j is the target of two sources (k and 2j - k) and each pixel takes the smaller error; the depth network sees frame j only.
      smoothness:
        type: string
        enum: [edge_aware, second_order]
        default: edge_aware
        description: Photometric objective only. Smoothness of the mean-normalised disparity, first derivatives weighted by the image edges (Yin et al., monodepth2) or second derivatives (Zhou et al.).
      smoothness_weight:
        type: number
        minimum: 0
        default: 1.0e-3
        description: Photometric objective only. Weight of the smoothness term (monodepth2, 1e-3).
      optimizer:
        type: string
        enum: [sgd, adam]
        default: sgd
        description: SGD with momentum (the paper) or Adam (how the photometric baselines were trained), both with the triangular cyclic learning rate.
      lr_min:
        type: number
        exclusiveMinimum: 0
        default: 1.0e-4
        description: Lower learning rate of the triangular cyclic schedule (paper, 1e-4).
      lr_max:
        type: number
        exclusiveMinimum: 0
        default: 1.0e-3
        description: Upper learning rate of the triangular cyclic schedule (paper, 1e-3).
      lr_half_cycle_steps:
        type: integer
        minimum: 1
        default: 2000
        description: Optimizer steps from lr_min to lr_max (authors' code, 2000).
      momentum:
        type: number
        minimum: 0
        maximum: 1
        default: 0.9
        description: SGD momentum (paper, 0.9).
      grad_clip_norm:
        type: number
        exclusiveMinimum: 0
        default: 10.0
        description: Gradients are clipped to this total norm (authors' code, 10).
      channels_last:
        type: boolean
        default: true
        description: Run the network in channels_last memory format (faster oneDNN kernels on a CPU).
      autocast:
        type: string
        enum: [auto, "off", bf16, fp16]
        default: auto
        description: Mixed precision of the network (layers and losses stay float32). auto is bf16 on a bf16 GPU, fp16 with gradient scaling on an older GPU, and on a CPU whichever of bf16 and float32 a timed forward and backward of the network at start finds faster (bf16 only when 1.1x faster; logged). off is float32.
      batch_parts:
        type: [integer, "null"]
        minimum: 1
        default: 1
        description: Parts of each batch whose forward and backward run at once, each on its own thread with one intra-op thread; gradients are added in a fixed order and batch normalisation runs over each part (docs/training.md). 1 is the whole batch at once; null is one part per thread of the job on a CPU (at most one per pair) and one on a GPU. On 2 CPU threads, 2 parts trained 1.1-1.5x faster but 2.6 % worse on the validation subject (docs/throughput.md), so 1 is the default.
      num_workers:
        type: integer
        minimum: 0
        default: 1
        description: DataLoader worker processes preparing pairs ahead of the step (0 prepares them in the training process).
      log_every_s:
        type: number
        exclusiveMinimum: 0
        default: 30
        description: Seconds between progress lines (pairs/s, data wait share, ETA) in the log.
  methods:
    type: object
    description: >
      The study's methods (docs/training.md, "Methods"), each named by its key and given as the
      keys of the training and model sections it replaces. sfl+dcl, the paper's method, must be
      one of them; its outputs are results/fold_{patient}/..., any other method's
      results/fold_{patient}/{method}/... The name sfm is kept for Table I's reference row
      (the sparse SfM depth itself).
    required: [sfl+dcl]
    default: {sfl+dcl: {}}
    propertyNames:
      pattern: "^[a-z0-9][a-z0-9+_-]*$"
      not:
        const: sfm
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        training:
          type: object
          description: Keys of the training section this method replaces.
        model:
          type: object
          description: Keys of the model section this method replaces.
  study:
    type: object
    additionalProperties: false
    description: The paper's studies across folds, methods and seeds (rule `study`, results/<name>/; docs/protocol.md). A study trains its own runs, all on train_threads threads, under results/<name>/fold_<patient>/<method>/seed<k>/.
    properties:
      name:
        type: string
        pattern: "^[A-Za-z0-9_-]+$"
        default: study
        description: The study's folder under results/ (its runs and tables), so that two studies (two test draws) live side by side.
      train_threads:
        type: integer
        minimum: 1
        default: 1
        description: Threads of every training of the study (the thread count changes a model as a seed does, so the runs of a study share it); two 1-thread trainings side by side use two cores best.
      seeds:
        type: object
        default: {}
        additionalProperties: {type: integer, minimum: 1}
        description: Seeds per method (seeds 0 .. n-1; seed k trains with training.seed + k); a method not named here has one, a named method outside study.methods is left out.
      comparisons:
        type: array
        default: []
        items:
          type: array
          items: {type: string}
          minItems: 2
          maxItems: 2
        description: The study's claims, the family of tests corrected together with Holm (comparisons.csv), each a pair [a, b] of study methods compared on SfM abs rel, dense abs rel and the CT residual. With several seeds of both in every fold the runs are paired by (fold, seed) (Wilcoxon signed-rank with a Hodges-Lehmann interval), else the seed means by fold (paired t-test with a t-interval).
      folds:
        type: array
        items: {type: string}
        minItems: 1
        description: Test patients of the cross-patient study (Fig. 4a); each gives a fold.
      methods:
        type: array
        items: {type: string}
        minItems: 1
        description: Methods compared (Table I, Fig. 4b), keys of `methods`.
      figure_fold:
        type: string
        description: The fold of Fig. 4b and Fig. 3 (per-method CT residuals, qualitative figure).
      scaling:
        type: string
        enum: [depth_scaling, median]
        default: depth_scaling
        description: How Table I scales each prediction to the SfM points before the errors.
  evaluation:
    type: object
    additionalProperties: false
    description: Prediction and evaluation (rules `predict`, `evaluate_*`, `evaluate`, `fuse`, `fusion`). Each rule gets only its sub-section, so a changed key reruns only that rule and what follows.
    required: [prediction, dense_truth, ct, fusion]
    properties:
      prediction:
        type: object
        additionalProperties: false
        description: Prediction and the Depth Scaling of predictions against sparse SfM depth.
        properties:
          batch_size:
            type: integer
            minimum: 1
            default: 8
            description: Frames per forward pass when predicting.
          epsilon:
            type: number
            exclusiveMinimum: 0
            default: 1.0e-8
            description: Epsilon of the Depth Scaling layer (eq. 6) when scaling predictions (paper, 1e-8).
          min_relative_depth:
            type: [number, "null"]
            exclusiveMinimum: 0
            maximum: 1
            default: null
            description: Shallow-point filter of the Depth Scaling of predictions; null (paper) lets every sparse point set the scale, a fraction (authors' code, 0.5) only the sparse points deeper than this fraction of the frame's mean sparse depth (as training.depth_scaling_min_relative_depth).
      dense_truth:
        type: object
        additionalProperties: false
        description: Evaluation against dense true depth (synthetic data only).
        properties:
          max_depth_mm:
            type: [number, "null"]
            exclusiveMinimum: 0
            default: null
            description: Cap of both scaled prediction and truth (peers cap at 150 mm on SCARED); null leaves them.
      ct:
        type: object
        additionalProperties: false
        description: CT-based evaluation (paper, Fig. 4).
        properties:
          n_points:
            type: integer
            minimum: 3
            default: 3000
            description: Points sampled uniformly (without replacement) from each frame's predicted cloud for the CT registration (paper, 3000).
          seed:
            type: integer
            default: 0
            description: Seed of the point sampling; frame f of a video uses seed + f.
          landmark_tolerance_mm:
            type: number
            exclusiveMinimum: 0
            default: 5.0
            description: Every landmark (x_mm, y_mm, z_mm) must lie within this distance of the CT surface, else the run stops naming both files (the units rule, docs/evaluation.md; a mesh in other units than mm fails it).
          landmark_leave_one_out:
            type: boolean
            default: true
            description: The initial alignment of a frame with 4 or more landmarks may leave one landmark out, whichever fit (all landmarks, or all but one) places the frame's cloud closest to the CT surface (docs/evaluation.md, step 5); false fits all landmarks, as the paper did.
      fusion:
        type: object
        additionalProperties: false
        description: Fusion of a video's depths into one TSDF model scored against CT (rules `fuse`, `fusion`; docs/evaluation.md, section 7). Sizes follow the video's median sparse SfM depth d, in scene (SfM) units.
        properties:
          scaling:
            type: string
            enum: [global, depth_scaling]
            default: global
            description: Scaling of the model written as fused.ply (both are scored); global = one median of sparse/predicted depth over the video, depth_scaling = each frame's eq. 6 scale.
          voxel_divisor:
            type: number
            exclusiveMinimum: 0
            default: 32.0
            description: TSDF voxel = d / voxel_divisor.
          truncation_voxels:
            type: number
            exclusiveMinimum: 0
            default: 4.0
            description: TSDF truncation in voxels.
          max_depth_ratio:
            type: number
            exclusiveMinimum: 0
            default: 2.0
            description: Depths beyond max_depth_ratio * d are not fused; the same range (in mm) bounds the viewed CT region.
          min_weight:
            type: number
            exclusiveMinimum: 0
            default: 3.0
            description: A voxel is surface only when at least this many frames saw it (TSDF weight).
          min_frames:
            type: integer
            minimum: 1
            default: 10
            description: Fewest SfM-registered frames a video needs for fusion (fewer is an error naming the video).
          completeness_mm:
            type: number
            exclusiveMinimum: 0
            default: 1.0
            description: A viewed CT point counts as covered when the model lies within this distance (mm).
          n_points:
            type: integer
            minimum: 3
            default: 5000
            description: Model vertices registered to CT by IMLOP (drawn uniformly).
          viewed_spacing_mm:
            type: number
            exclusiveMinimum: 0
            default: 0.25
            description: Spacing (mm) of the viewed CT points (voxel down-sampling of the camera rays' hits).
          seed:
            type: integer
            default: 0
            description: Seed of the vertex sampling for IMLOP.
  inference:
    type: object
    additionalProperties: false
    description: Depth for any video from a trained model, no SfM needed (rule `infer`, results/inference/{model}/{video}/).
    properties:
      batch_size:
        type: integer
        minimum: 1
        default: 8
        description: Frames per forward pass.
      height:
        type: [integer, "null"]
        minimum: 32
        multipleOf: 32
        default: null
        description: Network grid height the frames are resized to; null takes sparse_data.height, the resolution the pipeline's models are trained at (set it for a model trained at another resolution).
      width:
        type: [integer, "null"]
        minimum: 32
        multipleOf: 32
        default: null
        description: Network grid width; null takes sparse_data.width.
      point_clouds:
        type: boolean
        default: false
        description: Also write a coloured PLY point cloud per frame (points/NNNNNN.ply, network units, camera frame).
      preview_height:
        type: integer
        minimum: 16
        default: 256
        description: Height (pixels) of the preview video preview.mp4 (frame beside colour-mapped depth, both cropped to the crop box).
      preview_fps:
        type: number
        exclusiveMinimum: 0
        default: 10.0
        description: Frame rate of the preview video.
  imlop:
    type: object
    additionalProperties: false
    description: IMLOP similarity registration to the CT surface (CT-based evaluation).
    properties:
      theta_max_deg:
        type: number
        exclusiveMinimum: 0
        maximum: 180
        default: 15.0
        description: Hard bound on the rotation away from the landmark alignment, degrees.
      scale_bound:
        type: number
        minimum: 0
        exclusiveMaximum: 1
        default: 0.25
        description: The scale stays within s0 (1 - a) .. s0 (1 + a) of the landmark scale s0.
      translation_bound_mm:
        type: number
        minimum: 0
        default: 5.0
        description: The registered cloud's centroid stays within this distance (mm) of its place after the landmark alignment.
      max_iterations:
        type: integer
        minimum: 1
        default: 100
        description: Most IMLOP iterations (match, noise update, outlier test, bounded M step).
      outlier_chi2:
        type: number
        exclusiveMinimum: 0
        default: 14.16
        description: A match is an outlier when its squared distance exceeds this times sigma^2 (chi-square, 3 dof, 99.73 %).
      outlier_angle_sd:
        type: number
        exclusiveMinimum: 0
        default: 3.0
        description: A match is an outlier when its normal angle exceeds this many circular standard deviations of the vMF fit.
      min_sigma_mm:
        type: number
        exclusiveMinimum: 0
        default: 0.01
        description: Floor of the position noise sigma (mm); keeps 1 / sigma^2 finite on noise-free data.
      max_kappa:
        type: number
        exclusiveMinimum: 0
        default: 100000.0
        description: Cap of the orientation concentration kappa (Billings' code, 1e5).
      displacement_tol:
        type: number
        exclusiveMinimum: 0
        default: 0.02
        description: Converged when no point of the cloud moves more than this times the match noise sigma ...
      converged_iterations:
        type: integer
        minimum: 1
        default: 2
        description: ... in this many consecutive iterations.
      m_step_rounds:
        type: integer
        minimum: 1
        default: 3
        description: Alternations of centroid, rotation and scale inside one bounded M step.
      max_extrapolation:
        type: number
        minimum: 0
        default: 10.0
        description: Besl-McKay acceleration; when two successive updates agree in direction, extrapolate by at most this many update lengths (0 turns it off).
      match_neighbours:
        type: integer
        minimum: 1
        default: 16
        description: Triangles (nearest centroids around the closest triangle) searched by each oriented match.
