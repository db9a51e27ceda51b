# @package _global_
# The monocular 2D layout module (paper Sec. 3.2) on single-view synthetic samples:
#   layoutmvs train experiment=layout
#   layoutmvs train -m experiment=layout model.net.sequence=lstm,conv,transformer
defaults:
  - override /data: synthetic
  - override /model: layout

task_name: layout

data:
  root: ${paths.data_dir}/synthetic
  num_sources: 0          # every panorama is a sample (V = 1); the layout net sees one view

model:
  scheduler:
    _target_: torch.optim.lr_scheduler.CosineAnnealingLR
    _partial_: true
    T_max: ${trainer.max_epochs}
