# @package _global_
# Table 2 "Learned sem": c^s from an MLP on the semantic features, no attention.
#   layoutmvs train experiment=mvlayout_learned_sem
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_learned_sem

model:
  confidence:
    semantic: learned
    attention: false
