#!/usr/bin/env bash
# The ablation tables from one command (docs/training.md "The ablation sweep and its table"):
# train every row of conf/sweep/ablation.yaml for every seed, export each run, benchmark it as the
# `learned` method with true and with predicted 2D layouts, and write the tables with
# `layoutmvs ablation-table` (mean +- std per row over the seeds).
#
#   bash scripts/ablation.sh                   # the sweep's own budget (128 x 256, 750 steps; ~8 h on 2 CPU cores)
#   HEIGHT=64 EPOCHS=5 STEPS=100 JOBS=2 bash scripts/ablation.sh    # the small CPU budget of docs/training.md
#
# Settings (environment variables):
#   OUT          the sweep's folder (default outputs/ablation); runs land in OUT/<row>/seed_<seed>/
#   TRAIN, VAL   training / validation scene folders (default data/layout_train, data/layout_val)
#   ROWS         comma-separated experiments (default: all 11 rows of the sweep)
#   SEEDS        space-separated seeds (default "0 1 2")
#   HEIGHT, EPOCHS, STEPS, BATCH   the training budget (default: the sweep's 128, 5, 150, 4)
#   JOBS         rows trained side by side (default 1; each job gets OMP_NUM_THREADS=1 when JOBS > 1)
#   BENCH_ROOMS  benchmark rooms (default 10; the benchmark's generator seed 100, furnished, 3-4 views)
#   EXTRA        more Hydra overrides for every run (e.g. "trainer=gpu")
#   LAYOUTMVS_BIN  the layoutmvs executable to use (default: scripts/run.sh, the project's venv)
# A run folder whose bench folders are complete is not redone, so the script resumes after a stop.
# Exit codes: 0 done, 2 bad settings, otherwise the failing step's.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
# the layoutmvs command: $LAYOUTMVS_BIN if set (an installed entry point), else the project's own venv
run() { if [[ -n "${LAYOUTMVS_BIN:-}" ]]; then "$LAYOUTMVS_BIN" "$@"; else bash "$here/scripts/run.sh" "$@"; fi; }

OUT="${OUT:-outputs/ablation}"
TRAIN="${TRAIN:-data/layout_train}"
VAL="${VAL:-data/layout_val}"
ALL_ROWS="mvlayout,mvlayout_nosem,mvlayout_learned_sem,mvlayout_user_sem,mvlayout_attention,mvlayout_sphere,mvlayout_e2e,mvlayout_frozen,mvlayout_scale,mvlayout_scale_cascade,mvlayout_scale_noise"
ROWS="${ROWS:-$ALL_ROWS}"
SEEDS="${SEEDS:-0 1 2}"
HEIGHT="${HEIGHT:-128}"
EPOCHS="${EPOCHS:-5}"
STEPS="${STEPS:-150}"
BATCH="${BATCH:-4}"
JOBS="${JOBS:-1}"
BENCH_ROOMS="${BENCH_ROOMS:-10}"
EXTRA="${EXTRA:-}"

fail() { echo "scripts/ablation.sh: $1" >&2; exit 2; }
for v in HEIGHT EPOCHS STEPS BATCH JOBS BENCH_ROOMS; do
  [[ "${!v}" =~ ^[1-9][0-9]*$ ]] || fail "$v: expected a positive integer, got '${!v}'"
done
for s in $SEEDS; do [[ "$s" =~ ^[0-9]+$ ]] || fail "SEEDS: expected integers, got '$s'"; done
for d in "$TRAIN" "$VAL"; do [[ -d "$d" ]] || fail "no scene folder $d (make one with: layoutmvs generate --out $d ...)"; done
TRAIN="$(cd "$TRAIN" && pwd)"; VAL="$(cd "$VAL" && pwd)"
mkdir -p "$OUT"; OUT="$(cd "$OUT" && pwd)"
IFS=',' read -r -a rows <<< "$ROWS"

# one stream: train its rows for one seed (one Hydra multirun), then export and benchmark each run
stream() {
  local seed="$1"; shift
  local todo=()
  for r in "$@"; do [[ -f "$OUT/$r/seed_$seed/bench_true/metrics.json" ]] || todo+=("$r"); done
  [[ ${#todo[@]} -gt 0 ]] || return 0
  local list; list="$(IFS=','; echo "${todo[*]}")"
  # shellcheck disable=SC2086
  run train -m sweep=ablation "experiment=$list" "seed=$seed" \
      "data.root=$TRAIN" "data.val_root=$VAL" "data.height=$HEIGHT" "data.batch_size=$BATCH" data.num_workers=0 \
      "trainer.max_epochs=$EPOCHS" "trainer.limit_train_batches=$STEPS" \
      callbacks.progress_bar=null trainer.enable_progress_bar=false \
      "hydra.sweep.dir=$OUT" $EXTRA
  for r in "${todo[@]}"; do
    local R="$OUT/$r/seed_$seed"
    run export-checkpoint "$R/checkpoints/last.ckpt" "$R/model.safetensors" --meta "input_height=$HEIGHT"
    for lay in predicted true; do
      local B="$R/bench"; [[ $lay == true ]] && B="$R/bench_true"
      rm -rf "$B.partial"
      run demo --rooms "$BENCH_ROOMS" --views 3 4 --preset furnished --seed 100 --layouts "$lay" \
          --methods learned --ckpt "learned=$R/model.safetensors" --out "$B.partial" --no-progress --no-report
      rm -rf "$B"; mv "$B.partial" "$B"
    done
  done
}

[[ "$JOBS" -gt 1 ]] && export OMP_NUM_THREADS=1
for seed in $SEEDS; do  # seed by seed, so that a stopped sweep has whole seeds
  pids=()
  for ((j = 0; j < JOBS; j++)); do
    part=()
    for ((i = j; i < ${#rows[@]}; i += JOBS)); do part+=("${rows[i]}"); done
    [[ ${#part[@]} -gt 0 ]] || continue
    stream "$seed" "${part[@]}" > "$OUT/stream_${seed}_$j.log" 2>&1 &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p" || { echo "scripts/ablation.sh: a stream failed; see $OUT/stream_${seed}_*.log" >&2; exit 1; }; done
done

run ablation-table "$OUT" --rows "$ROWS" --bench-dir bench_true --out "$OUT/table_true_layouts.md" --json "$OUT/table_true_layouts.json"
run ablation-table "$OUT" --rows "$ROWS" --bench-dir bench --out "$OUT/table_predicted_layouts.md" --json "$OUT/table_predicted_layouts.json"
