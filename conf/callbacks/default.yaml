# Callbacks added to the Trainer (each entry with a _target_; set one to null to drop it).
model_checkpoint:
  _target_: pytorch_lightning.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-epoch{epoch:03d}"
  monitor: val/iou_2d
  mode: max
  save_top_k: 1
  save_last: false         # Lightning's save_last copies only epochs that improved the monitor: see below
  auto_insert_metric_name: false

# last.ckpt: the latest epoch, every epoch (no monitor: the newest one is kept). Resume with
# ckpt_path=.../checkpoints/last.ckpt; export-checkpoint and ablation-table take the last epoch from it.
last_checkpoint:
  _target_: pytorch_lightning.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last
  save_top_k: 1
  every_n_epochs: 1
  enable_version_counter: false

progress_bar:
  _target_: pytorch_lightning.callbacks.TQDMProgressBar
  refresh_rate: 1

lr_monitor:
  _target_: pytorch_lightning.callbacks.LearningRateMonitor
  logging_interval: epoch
