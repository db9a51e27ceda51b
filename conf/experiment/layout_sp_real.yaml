# @package _global_
# The layout network for real photographs (docs/training.md, "The layout network on real photographs"):
# layout_sp plus the augmentations real layout networks train with (HorizonNet's pano stretch, flips,
# yaw roll, colour and gamma jitter, random erasing at the nadir), on data mixing the photo-real preset.
#   layoutmvs train experiment=layout_sp_real data.root=data/layout_train_real
defaults:
  - layout_sp

task_name: layout_sp_real

data:
  augment:
    stretch_prob: 0.5
    colour: true
    nadir_prob: 0.5
