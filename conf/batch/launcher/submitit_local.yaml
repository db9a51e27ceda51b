# @package _global_
# hydra-submitit-launcher's local executor: every job a process of its own, started and watched by submitit
# (what submitit_slurm does on a cluster, on this machine: use it to try a cluster run here).
defaults:
  - override /hydra/launcher: submitit_local
hydra:
  launcher:
    timeout_min: 60
    cpus_per_task: 1
    mem_gb: 4
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
