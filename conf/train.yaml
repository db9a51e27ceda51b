# The primary config of the training app (layoutmvs/train.py):
#   layoutmvs train [-m] [overrides...]          (or: python -m layoutmvs.train [-m] [overrides...])
# Shipped in the wheel as the package layoutmvs.conf; Hydra reads it as pkg://layoutmvs.conf.
# Order matters: each later entry overrides the earlier ones (experiment, then sweep, then debug),
# and command-line overrides win over everything.
defaults:
  - _self_
  - data: synthetic
  - model: layout
  - callbacks: default
  - logger: csv
  - trainer: cpu            # cpu | gpu | ddp (GPUs) | ddp_cpu (2 CPU processes, gloo)
  - hydra: default
  # e.g. `layoutmvs train experiment=layout_sp`
  - experiment: null
  # a sweep's parameters and shared budget, with -m: `layoutmvs train -m sweep=ablation data.root=...`
  - sweep: null
  # debugging setups (conf/debug/): `debug=fdr` (fast_dev_run), `debug=overfit`, `debug=limit`, `debug=default`
  - debug: null

hydra:
  # $LAYOUTMVS_CONF: an extra config folder, searched after the shipped configs (it adds configs, e.g. your
  # own experiment/*.yaml; a shipped config of the same name wins). Unset: the shipped configs again (a no-op).
  searchpath:
    - ${oc.env:LAYOUTMVS_CONF,pkg://layoutmvs.conf}

# The name of the run (folder under paths.log_dir); experiments set their own.
task_name: train

# Seed of pytorch_lightning.seed_everything (python, numpy, torch, and the DataLoader workers).
seed: 0

# Checkpoint to resume training from, e.g. outputs/layout/runs/<date>/checkpoints/last.ckpt
# (`last` resumes from last.ckpt of the ModelCheckpoint's folder, i.e. with the same hydra.run.dir).
ckpt_path: null

# Weights to start from (fine-tuning: a new optimizer and schedule, epoch 0), an exported
# .safetensors or a run's .ckpt, e.g. layoutmvs/checkpoints/mvlayout.safetensors. Unlike ckpt_path,
# nothing else is restored.
init_from: null

# Also run the test split with the best checkpoint after fitting.
test: false

# A metric from the returned metrics that the Hydra app returns (for sweepers), e.g. val/iou_2d.
optimized_metric: null

paths:
  # Relative to the directory `layoutmvs train` runs in, unless $LAYOUTMVS_ROOT anchors them.
  root_dir: ${oc.env:LAYOUTMVS_ROOT,.}
  data_dir: ${paths.root_dir}/data
  log_dir: ${paths.root_dir}/outputs   # git-ignored
  # This run's folder (Hydra: hydra.run.dir, or the sweep's job folder in multirun).
  output_dir: ${hydra:runtime.output_dir}
