# TensorBoard event files under <output_dir>/tensorboard/ (needs the tensorboard package).
tensorboard:
  _target_: pytorch_lightning.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  default_hp_metric: false
