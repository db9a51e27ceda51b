# @package _global_
# Table 3 "Activate c^a": the self-attention confidence alone (c^s fixed at 1).
#   layoutmvs train experiment=mvlayout_attention
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_attention

model:
  confidence:
    semantic: none
    attention: true
