# Real footage, on top of config/config.yaml: the 35 in-vivo sinus frames of
# ../shared/data/real_sinus_dev with their known intrinsics and field-of-view mask (README,
# "Real footage, step by step"):
#   snakemake --cores 2 results/inference/<model>/sinus1 --configfile config/real_sinus/config.yaml
videos: config/real_sinus/videos.tsv
cameras: config/real_sinus/cameras.tsv
folds: {test: [], validation: []}  # no training here: training data and inference only
undistort:
  processing_width: 720  # 1920x1080 frames to 720x405: SfM, sparse data and depth at this size
sfm:
  first_octave: -1  # SIFT on the doubled image: real tissue needs it (docs/training-data.md)
