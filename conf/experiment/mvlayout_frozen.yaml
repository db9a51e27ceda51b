# @package _global_
# The frozen layout module: as mvlayout_e2e but the layout net (shipped weights) is fixed.
#   layoutmvs train experiment=mvlayout_frozen
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_frozen

model:
  layout_net:
    _target_: layoutmvs.models.layout_net.LayoutNet
    channels: [32, 64, 128, 256]
    hidden: 128
    sequence: lstm
    step: 4
  feature_source: layout
  freeze_layout: true
  layout_init: shipped
