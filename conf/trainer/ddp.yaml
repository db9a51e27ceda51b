# Distributed data parallel over several GPUs of one machine.
defaults:
  - gpu

strategy: ddp
devices: 2
num_nodes: 1
sync_batchnorm: false   # the layout net uses GroupNorm
precision: bf16-mixed   # as gpu.yaml
