# @package _global_
# Table 2 "User spec sem": c^s = 1 for ceiling, floor and wall (predicted semantics), no attention.
#   layoutmvs train experiment=mvlayout_user_sem
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_user_sem

model:
  confidence:
    semantic: user
    attention: false
