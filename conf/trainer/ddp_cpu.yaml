# Distributed data parallel over 2 processes on the CPU (gloo backend): a DDP run without GPUs, e.g. to
# check a multi-process setup before it goes to the GPUs (`layoutmvs train trainer=ddp_cpu ...`).
# Lightning starts the second process by re-running the command line (with the same hydra.run.dir).
# Gradients are averaged over the processes: the effective batch is devices x data.batch_size.
defaults:
  - cpu

strategy:
  _target_: pytorch_lightning.strategies.DDPStrategy
  process_group_backend: gloo
devices: 2
num_nodes: 1
sync_batchnorm: false   # the layout net uses GroupNorm
