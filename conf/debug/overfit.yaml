# @package _global_
# Overfit the same few training batches (also used for validation): the training loss should go to ~0.
#   layoutmvs train experiment=layout debug=overfit data.root=...
defaults:
  - default

trainer:
  max_epochs: 20
  overfit_batches: 3

# no checkpoints (the monitored validation metric is measured on the training batches here)
callbacks:
  model_checkpoint: null
  last_checkpoint: null
