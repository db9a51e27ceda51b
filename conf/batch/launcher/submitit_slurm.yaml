# @package _global_
# SLURM through hydra-submitit-launcher: one array task per scene (pip install 'layoutmvs[batch]').
# Every key can be changed with `layoutmvs batch ... --launcher submitit_slurm -L KEY=VALUE`, e.g.
#   -L partition=cpu -L timeout_min=120 -L mem_gb=8 -L cpus_per_task=4 -L account=myproject
# `--jobs N` sets array_parallelism (how many of the array's tasks run at once).
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    partition: null          # the cluster's default partition
    timeout_min: 60          # per scene; a ZInD tour of ~45 panoramas takes 2-3 minutes at 2-3 s per view
    cpus_per_task: 2
    mem_gb: 4                # a worker peaked at 0.77 GB on 256 x 512 synthetic scenes (docs/benchmarks.md)
    tasks_per_node: 1
    nodes: 1
    array_parallelism: 256
    signal_delay_s: 30
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
