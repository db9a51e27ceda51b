# @package _global_
# Table 2 "Without sem" / Table 3 "Fix c^s and c^a": no semantic and no attention confidence.
#   layoutmvs train experiment=mvlayout_nosem
defaults:
  - mvlayout
  - _self_

task_name: mvlayout_nosem

model:
  confidence:
    semantic: none
    attention: false
