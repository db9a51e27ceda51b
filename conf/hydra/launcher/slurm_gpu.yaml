# The project's SLURM preset for training jobs: hydra-submitit-launcher's submitit_slurm with one GPU per
# job (`pip install layoutmvs[cluster]`). Every key can be overridden on the command line, e.g.
#   layoutmvs train -m sweep=ablation hydra/launcher=slurm_gpu hydra.launcher.partition=gpu trainer=gpu ...
# For DDP over N GPUs of one node in each job: hydra.launcher.gpus_per_node=N hydra.launcher.tasks_per_node=N
# trainer=ddp trainer.devices=N (Lightning reads the ranks of the N SLURM tasks).
defaults:
  - submitit_slurm

timeout_min: 180
gpus_per_node: 1
tasks_per_node: 1        # = trainer.devices (one SLURM task per GPU)
cpus_per_task: 8
mem_gb: 32
signal_delay_s: 120
