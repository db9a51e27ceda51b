# @package _global_
# The ablation sweep (README "Ablations"; paper Tables 2 and 3 and the layout homography): every
# mvlayout_* row x 3 seeds, all with the same budget, 5 epochs x 150 steps of batch 4 at 128 x 256.
#   layoutmvs train -m sweep=ablation data.root=data/layout_train data.val_root=data/layout_val
#   layoutmvs train -m sweep=ablation hydra/launcher=submitit_local ... (or submitit_slurm on a cluster)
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
      experiment: mvlayout,mvlayout_nosem,mvlayout_learned_sem,mvlayout_user_sem,mvlayout_attention,mvlayout_sphere,mvlayout_e2e,mvlayout_frozen
      seed: 0,1,2
