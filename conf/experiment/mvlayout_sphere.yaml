# @package _global_
# Ablation of the layout homography: the same network on a sphere-sweep cost volume; per-pixel
# ranges become plane distances through each element's normal (a differentiable fixed-orientation fit).
#   layoutmvs train experiment=mvlayout_sphere
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_sphere

model:
  mvs:
    sweep: sphere
