# @package _global_
# Paper Table 4 "MVSNet": the pixel-level baseline (sphere sweep, per-pixel soft-argmin range,
# L1 on the true depth map); "MVSNet + PF" is the plane fit at reconstruction (--method mvsnet-pf).
#   layoutmvs train experiment=mvsnet
defaults:
  - mvlayout
  - _self_

task_name: mvsnet

model:
  mvs:
    sweep: sphere
  confidence:
    semantic: none
    attention: false
  losses:
    depth_loss: pixel
