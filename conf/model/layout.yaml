# Monocular 2D layout network (HorizonNet-style, paper Sec. 3.2) trained with eq. (1).
_target_: layoutmvs.systems.layout.LayoutSystem

net:
  _target_: layoutmvs.models.layout_net.LayoutNet
  channels: [32, 64, 128, 256]   # four encoder stages (strides 4, 8, 16, 32)
  hidden: 128
  sequence: lstm                 # lstm | conv | transformer
  dropout: 0.0
  step: 4                        # heads run at W / step columns

# A room-height regressor for the scale-prediction baseline (experiment=layout_sp); null: none.
scale_head: null

optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 3.0e-4
  weight_decay: 1.0e-4

# e.g. {_target_: torch.optim.lr_scheduler.CosineAnnealingLR, _partial_: true, T_max: ${trainer.max_epochs}}
scheduler: null
scheduler_interval: epoch        # epoch | step
scheduler_monitor: val/loss      # for ReduceLROnPlateau

corner_weight: 1.0
scale_weight: 1.0
postprocess: manhattan           # manhattan | general (validation / test layouts)
fixed_camera_height: 1.6         # the fixed-height scale baseline that is logged alongside
