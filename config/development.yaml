# The development study: candidate defaults on the development folds (docs/protocol.md). Each
# development subject (dev1, dev2 like the test patients; dev3 colon-like, another camera) is
# the test subject of one fold whose training videos are the training videos of the sheet and
# whose validation subject is cadaver1; no test patient is ever scored here.
#   snakemake --cores 2 study --configfile config/development.yaml
# writes results/development/ (Table I, the comparisons, every run). A candidate is a method
# below: the default (sfl+dcl) with one key changed.
folds: {test: [], validation: [cadaver1]}
methods:
  growth8:
    model: {growth: 8}
  clip10:
    training: {grad_clip_norm: 10.0}
study:
  name: development
  train_threads: 1
  folds: [dev1, dev2, dev3]
  methods: [sfl+dcl, growth8, clip10, photometric-l1, photometric-ssim]
  seeds: {sfl+dcl: 1, sfl: 1}  # one run per candidate and fold
  comparisons: [[sfl+dcl, growth8], [sfl+dcl, clip10], [photometric-l1, photometric-ssim]]
  figure_fold: dev1
  scaling: depth_scaling
