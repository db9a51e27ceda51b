# One GPU. CUDA has no deterministic kernels for some backward passes used here (index/scatter
# additions of the column resampling), so determinism is "warn" instead of an error.
defaults:
  - cpu

accelerator: gpu
devices: 1
deterministic: warn
# bf16 autocast (weights and optimizer in float32); 32-true for full precision.
precision: bf16-mixed
