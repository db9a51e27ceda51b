# @package _global_
# The frozen layout module: as mvlayout_e2e (its layout net, initialised from the shipped checkpoint) but fixed.
#   layoutmvs train experiment=mvlayout_frozen
defaults:
  - mvlayout_e2e
  - _self_

task_name: mvlayout_frozen

model:
  features:
    freeze_layout: true
