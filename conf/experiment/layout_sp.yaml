# @package _global_
# The scale-prediction (SP) baseline: the layout net plus a DuLa-Net-style room-height head on its
# pooled deepest features; camera height = room height / (1 + ceiling-to-camera-height ratio of the layout).
#   layoutmvs train experiment=layout_sp
defaults:
  - override /data: synthetic
  - override /model: layout

task_name: layout_sp

data:
  root: ${paths.data_dir}/synthetic
  num_sources: 0

model:
  scale_head:
    _target_: layoutmvs.models.scale_head.ScaleHead
    in_features: ${model.net.channels[3]}   # LayoutNet's feature size: its last (4th) stage's channels
    hidden: 64
  scale_weight: 1.0
  scheduler:
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_epochs}
