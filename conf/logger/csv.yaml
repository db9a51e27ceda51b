# metrics.csv and hparams.yaml (the whole composed config) under <output_dir>/csv/version_*/
csv:
  _target_: pytorch_lightning.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
