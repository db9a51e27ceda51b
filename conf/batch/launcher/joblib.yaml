# @package _global_
# One machine, N worker processes: hydra-joblib-launcher (pip install 'layoutmvs[batch]').
# `layoutmvs batch --launcher joblib --jobs N` sets n_jobs.
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
