# The fresh test draw (docs/protocol.md): five new test patients, named before anything ran on
# them and never looked at before their study: patient6 .. patient10 (generated from their
# names like patient1 .. patient5, each with its own endoscope), with the validation subject
# cadaver1. Each fold trains on the other four, as the study of patient1 .. patient5 does.
#   snakemake --cores 2 study --configfile config/study_fresh.yaml
# writes results/study_fresh/; the defaults are those of config/config.yaml, fixed before this
# draw ran.
videos: config/study_fresh/videos.tsv
cameras: config/study_fresh/cameras.tsv
folds: {test: [], validation: [cadaver1]}
study:
  name: study_fresh
  folds: [patient6, patient7, patient8, patient9, patient10]
  figure_fold: patient6
