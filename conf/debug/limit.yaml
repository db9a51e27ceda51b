# @package _global_
# A few batches of each split for a few epochs: epoch ends, validation, checkpoints and resuming.
#   layoutmvs train experiment=layout debug=limit data.root=...
defaults:
  - default

trainer:
  max_epochs: 3
  limit_train_batches: 4
  limit_val_batches: 2
  limit_test_batches: 2
