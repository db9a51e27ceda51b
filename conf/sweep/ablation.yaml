# @package _global_
# The ablation sweep (docs/training.md "Ablations"; paper Tables 2-4: the semantic and attention
# confidences, the layout homography against the sphere sweep, the layout module end to end or frozen,
# and the hypotheses: range against scale relative to the 2D layout, with and without a cascade, and
# trained with noisy units for predicted layouts): 11 rows x 3 seeds, all with the same budget,
# 5 epochs x 150 steps of batch 4 at 128 x 256. scripts/ablation.sh runs it, benchmarks every run and
# writes the tables.
#   layoutmvs train -m sweep=ablation data.root=data/layout_train data.val_root=data/layout_val
#   layoutmvs train -m sweep=ablation hydra/launcher=submitit_local ... (or submitit_slurm on a cluster)
#   layoutmvs ablation-table outputs/ablation --out outputs/ablation/table.md   (mean +- std per row)
# Runs land in outputs/ablation/<experiment>/seed_<seed>/ (checkpoints/last.ckpt, csv/, .hydra/).
# Command-line overrides win over the budget below (e.g. trainer.max_epochs=10); a command-line value for
# a swept key replaces its list (e.g. seed=0 for one seed per row).

data:
  height: 128
  batch_size: 4
  num_workers: 0

trainer:
  max_epochs: 5
  limit_train_batches: 150

hydra:
  sweep:
    dir: ${paths.log_dir}/ablation
    subdir: ${task_name}/seed_${seed}
  sweeper:
    params:
      experiment: mvlayout,mvlayout_nosem,mvlayout_learned_sem,mvlayout_user_sem,mvlayout_attention,mvlayout_sphere,mvlayout_e2e,mvlayout_frozen,mvlayout_scale,mvlayout_scale_cascade,mvlayout_scale_noise
      seed: 0,1,2
