# @package _global_
# Hypotheses relative to the 2D layout (issue 15, item 1): element e is swept at s_i x its distance at
# camera height 1, with D = 32 camera heights s_i log-spaced in [0.5, 3] m shared by all elements (5.9 %
# steps for every element, instead of 0.31 m steps over 0.3-10 m); eq. 4 in log s. Otherwise the full
# model (mvlayout), at the same D: the equal-budget comparison with mvlayout (range) and mvlayout_sphere.
#   layoutmvs train experiment=mvlayout_scale
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_scale

model:
  mvs:
    hypotheses: scale
    scale_min: 0.5
    scale_max: 3.0
    horizontal_d_max: null   # a range setting
