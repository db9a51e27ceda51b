# @package _global_
# Scale hypotheses with a second, finer stage (CasMVSNet): stage 1 sweeps D = 16 scales over [0.5, 3] m,
# stage 2 another 16 per element, uniform in log s over +- 2 stage-1 bins around stage 1's estimate
# (a 3.2 % step, against 5.9 % for D = 32 in one stage), with its own 3D U-Net; the losses apply to both stages. 16 + 16 = the 32 hypotheses of
# mvlayout / mvlayout_scale / mvlayout_sphere, so the volumes hold the same number of voxels.
#   layoutmvs train experiment=mvlayout_scale_cascade
defaults:
  - mvlayout_scale
  - _self_

task_name: mvlayout_scale_cascade

model:
  mvs:
    num_hypotheses: 16
    cascade_hypotheses: 16
    cascade_window: 2.0
