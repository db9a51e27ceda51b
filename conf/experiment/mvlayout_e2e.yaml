# @package _global_
# End to end (paper eq. 6): the layout net (initialised from the shipped checkpoint) shares its
# stride-4 encoder stage as the MVS features and is trained with the layout loss plus the depth loss.
#   layoutmvs train experiment=mvlayout_e2e
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_e2e

model:
  layout_net:
    _target_: layoutmvs.models.layout_net.LayoutNet
    channels: [64, 96, 192, 384]   # the shipped layout_sp.safetensors (experiment=layout_sp_real_wide)
    hidden: 192
    sequence: lstm
    step: 4
  features:
    feature_source: layout
    freeze_layout: false
    layout_init: shipped
