# @package _global_
# The shipped layout network (docs/training.md, "Stage 2, round 2"): layout_sp_real's augmentations, a wider
# backbone (1.5-2x the channels of model/layout.yaml, hidden 192), trained from scratch on mixed + photo-real renders.
#   layoutmvs train experiment=layout_sp_real_wide data.root=data/layout_mix_b data.val_root=data/layout_val
defaults:
  - layout_sp_real

task_name: layout_sp_real_wide

model:
  net:
    channels: [64, 96, 192, 384]   # stem 32; every stage's height-compression width (c // 4) a multiple of 8
    hidden: 192
  optimizer:
    lr: 1.0e-3

data:
  height: 128
  batch_size: 8

trainer:
  max_epochs: 30
  limit_train_batches: 150
