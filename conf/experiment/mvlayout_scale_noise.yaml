# @package _global_
# Scale hypotheses trained for predicted 2D layouts: as mvlayout_scale, but in training each element's
# distance at camera height 1 (the hypotheses' unit) is multiplied by exp(N(0, 0.15^2)), drawn per
# element and step, while the targets stay the true distances. A predicted layout's walls are off by a
# factor each, so at inference one view's elements peak at different scale indices, which training on
# true layouts alone never shows the 3D U-Net.
#   layoutmvs train experiment=mvlayout_scale_noise
defaults:
  - mvlayout_scale
  - _self_

task_name: mvlayout_scale_noise

model:
  losses:
    unit_noise: 0.15
