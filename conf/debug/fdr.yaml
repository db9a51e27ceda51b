# @package _global_
# fast_dev_run: one training and one validation batch (and one test batch with test=true), nothing
# written by loggers or checkpoints: does the whole pipeline run?
#   layoutmvs train experiment=mvlayout debug=fdr data.root=...
defaults:
  - default

trainer:
  fast_dev_run: true
