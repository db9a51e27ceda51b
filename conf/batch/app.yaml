# The Hydra app of `layoutmvs batch` (layoutmvs/batch/app.py; config root pkg://layoutmvs.conf.batch).
# `layoutmvs batch SCENE_DIR... --out DIR` writes DIR/.batch/plan.json and runs
#   python -m layoutmvs.batch.app -m plan=DIR/.batch/plan.json 'job=range(0,K)' launcher=<name> [hydra.launcher.KEY=VALUE...]
# one job per scene that needs work (the plan's "todo" list); the same command line can be run by hand.
defaults:
  - launcher: basic        # conf/batch/launcher/*.yaml: basic (serial), joblib, submitit_local, submitit_slurm
  - override hydra/hydra_logging: none
  - override hydra/job_logging: none
  - _self_

plan: ???   # DIR/.batch/plan.json
job: ???    # the job's index into the plan's "todo" list

hydra:
  output_subdir: null      # no .hydra/ config copies: the plan is the record
  run:
    dir: ${hydra.sweep.dir}/single
  sweep:
    dir: ???               # DIR/.batch/runs/<stamp> (given by `layoutmvs batch`)
    subdir: ${hydra.job.num}
  job:
    chdir: false
