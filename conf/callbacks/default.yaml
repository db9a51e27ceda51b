# Callbacks added to the Trainer (each entry with a _target_; set one to null to drop it).
model_checkpoint:
  _target_: pytorch_lightning.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-epoch{epoch:03d}"
  monitor: val/iou_2d
  mode: max
  save_top_k: 1
  save_last: true          # last.ckpt: resume with ckpt_path=.../checkpoints/last.ckpt
  auto_insert_metric_name: false

progress_bar:
  _target_: pytorch_lightning.callbacks.TQDMProgressBar
  refresh_rate: 1

lr_monitor:
  _target_: pytorch_lightning.callbacks.LearningRateMonitor
  logging_interval: epoch
