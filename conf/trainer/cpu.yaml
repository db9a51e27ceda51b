# Lightning Trainer on the CPU (the callbacks and loggers are added by layoutmvs.train.train).
_target_: pytorch_lightning.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
min_epochs: 1
max_epochs: 20
limit_train_batches: null   # null: all; an int (batches) or a fraction
limit_val_batches: null
log_every_n_steps: 10
check_val_every_n_epoch: 1
gradient_clip_val: null
precision: 32-true
# Same seed -> same numbers (torch.use_deterministic_algorithms).
deterministic: true
enable_progress_bar: true
fast_dev_run: false         # true: one training and one validation batch, nothing written by loggers/checkpoints
