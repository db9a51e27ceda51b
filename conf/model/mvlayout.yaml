# The MVS module of MVLayoutNet (paper Sec. 3.3-3.5): layout cost volume -> 3D U-Net -> one depth
# probability curve and one plane distance per layout element, pixels weighted by c = c^a * c^s.
# Switches (Hydra overrides): model.mvs.sweep=layout|sphere, model.mvs.hypotheses=range|scale,
# model.mvs.cascade_hypotheses=0|D2, model.confidence.semantic=none|user|learned,
# model.confidence.attention=true|false, model.features.feature_source=own|layout,
# model.features.freeze_layout=true|false.
_target_: layoutmvs.systems.mvlayout.MVLayoutSystem

mvs:
  _target_: layoutmvs.models.mvs.LayoutMVS
  feature_net:
    _target_: layoutmvs.models.mvs.FeatureNet
    out_channels: 16
    base: 8
  feature_channels: 16
  regularizer_base: 8
  num_hypotheses: 32         # D (a multiple of 4)
  d_min: 0.3                 # metres
  d_max: 10.0
  spacing: linear            # linear | inverse
  sweep: layout              # layout (layout homography) | sphere (sphere sweep ablation)
  horizontal_d_max: null     # e.g. 5.0: ceiling and floor hypotheses in [d_min, 5 m] (layout sweep, range only)
  chunk_size: 16
  # range: D metric distances in [d_min, d_max] shared by all elements (the paper's; checkpoints made before
  # this switch are range) | scale: element e swept at s_i x its distance at camera height 1 (the 2D layout's
  # shape), s_i log-spaced camera heights in [scale_min, scale_max] (layout sweep only; experiment=mvlayout_scale)
  hypotheses: range
  scale_min: 0.5             # metres (camera heights)
  scale_max: 3.0
  cascade_hypotheses: 0      # D2 > 0 (a multiple of 4, scale only): a second stage with its own 3D U-Net
  cascade_window: 2.0        # ... over +- this many first-stage bins around the first stage's estimate

# Self-attention confidence c^a (a four-layer CNN, learned only through the depth loss).
attention_head:
  _target_: layoutmvs.models.confidence.AttentionHead
  hidden: 16
semantic_head:
  _target_: layoutmvs.models.confidence.SemanticHead
  base: 16
semantic_mlp:
  _target_: layoutmvs.models.confidence.SemanticMLP
  feature_channels: ${model.semantic_head.base}
  hidden: 16

# The layout network inside the system (null: none; the 2D layouts then come from the data in training
# and from the layout checkpoint at reconstruction time). See experiment=mvlayout_e2e.
layout_net: null

# Which confidences c = c^a c^s: attention on/off; semantic c^s none (1) | user (1 for ceiling, floor,
# wall) | learned (an MLP); semantic_source predicted (the semantic head) | given (the data's label maps).
confidence:
  _target_: layoutmvs.models.confidence.ConfidenceConfig
  attention: true
  semantic: user
  semantic_source: predicted

features:
  _target_: layoutmvs.systems.mvlayout.FeatureSourceConfig
  feature_source: own        # own (the MVS feature net) | layout (the layout net's stride-4 stage)
  freeze_layout: true
  layout_init: null          # null | shipped | path of an exported checkpoint

losses:
  _target_: layoutmvs.systems.mvlayout.MVSLossConfig
  depth_loss: element        # element (eq. 5) | pixel (the MVSNet baseline, needs mvs.sweep=sphere)
  depth_weight: 1.0
  aux_pixel_weight: 0.0      # > 0: an auxiliary dense per-pixel L1 (not in the paper; the shipped recipe uses 1.0)
  semantic_weight: 0.5
  unit_noise: 0.0            # > 0 (scale hypotheses): in training, unit distances x exp(N(0, unit_noise^2)), a predicted layout's shape error
  layout_weight: 1.0
  corner_weight: 1.0

optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 1.0e-3
  weight_decay: 1.0e-4
scheduler:
  _target_: torch.optim.lr_scheduler.CosineAnnealingLR
  _partial_: true
  T_max: ${trainer.max_epochs}
scheduler_interval: epoch
