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
    channels: [64, 96, 192, 384]   # the shipped layout_sp.safetensors (experiment=layout_sp_real_wide)
    hidden: 192
    sequence: lstm
    step: 4
  feature_source: layout
  freeze_layout: true
  layout_init: shipped
