# Real footage, on top of config/config.yaml: the 35 in-vivo sinus frames of
# ../shared/data/real_sinus_dev with their known intrinsics and field-of-view mask
# (docs/training-data.md, "Real footage, step by step"):
#   snakemake --cores 2 results/inference/<model>/sinus1 --configfile config/real_sinus/config.yaml
videos: config/real_sinus/videos.tsv
cameras: config/real_sinus/cameras.tsv
folds: {test: [], validation: []}  # no training here: training data and inference only
# SfM options of the camera (first_octave -1: SIFT on the doubled image, which real tissue
# needs) are in its row of cameras.tsv.
