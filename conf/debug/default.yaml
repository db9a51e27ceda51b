# @package _global_
# The common debugging setup (as in lightning-hydra-template): one epoch on the CPU in one process,
# deterministic, full precision, no loggers, data loaded in the main process, runs under outputs/debug/.
#   layoutmvs train experiment=layout debug=default data.root=...
# The other debug configs build on it: debug=fdr | overfit | limit.
# Add trainer.detect_anomaly=true to find the operation that produced a NaN (slow).

task_name: debug

# no loggers (nothing written to csv/ or tensorboard/); checkpoints are still written
logger: null

trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  deterministic: true

data:
  num_workers: 0          # exceptions in the main process, easy to step through
  loader:
    pin_memory: false

hydra:
  job_logging:
    root:
      level: DEBUG
