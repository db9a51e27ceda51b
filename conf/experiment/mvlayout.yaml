# @package _global_
# MVLayoutNet, the full model (paper Table 1 "Ours", Table 3 row 3: c^s user-specified and c^a on):
#   layoutmvs train experiment=mvlayout
#   layoutmvs train -m experiment=mvlayout model.confidence.semantic=none,user,learned
defaults:
  - override /data: synthetic
  - override /model: mvlayout

task_name: mvlayout

data:
  root: ${paths.data_dir}/synthetic
  num_sources: 2
  samples:
    view_selection: random

# The shipped recipe's settings (inherited by every mvlayout_* ablation, so rows differ by one switch):
# ceiling/floor hypotheses in [0.3, 5] m (walls 0.3-10 m) and the auxiliary dense pixel loss.
model:
  mvs:
    horizontal_d_max: 5.0
  losses:
    aux_pixel_weight: 1.0

callbacks:
  model_checkpoint:
    monitor: val/depth_rmse
    mode: min
