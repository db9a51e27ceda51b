# @package _global_
# Serial: Hydra's basic launcher runs the jobs one after the other in the app's process.
defaults:
  - override /hydra/launcher: basic
