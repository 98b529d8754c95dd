#!/usr/bin/env bash
# The learned baselines of issue 16 (TD-MPC2, DreamerV3, Diffusion Policy) trained offline on
# the paper-preset dataset, each under one wall-clock budget, then a slim checkpoint and its
# model card per model in CKPT_DIR (found by `tactic eval --controller tdmpc2 | dreamerv3 |
# diffusion-policy` for the tasks of that checkpoint group: checkpoints/maze/ serves `maze`
# and `maze-dynamic`).
#   bash scripts/train_baselines_v1.sh [DATA] [CKPT_DIR]     # defaults: data/maze checkpoints/maze
#
# Budget: BASELINE_BUDGET_MIN minutes of wall clock per model (Lightning's max_time), default
# 35: the training compute of TACTIC's own models for this Maze, rounded (world model 22.9 min
# + draft 8.2 min + IQL value ~3 min = 34.1 min on 2 threads, scripts/train_maze_v1.sh), so
# each baseline gets about the compute TACTIC got (issue 16's fairness rule). Threads:
# OMP_NUM_THREADS, default 2, as TACTIC's runs. The configs' max_epochs still apply (an
# earlier stop is reported on the card). Validation: every BASELINE_VAL_EVERY_TDMPC2 (200) /
# BASELINE_VAL_EVERY_DREAMERV3 (40) batches on BASELINE_VAL_BATCHES_* (20 / 8) held-out
# batches, Diffusion Policy after every epoch: a budget-limited run ends inside an epoch and
# Lightning does not validate at a max_time stop. These cadences were not timed on data/maze.
#
# Resumable at the granularity of a finished checkpoint: a model whose CKPT_DIR file exists
# is skipped; rerun to do what is missing. Each run logs to RUNS/<model>_v1/version_<n>
# (RUNS: BASELINE_RUNS, default runs). Extra `tactic fit` arguments per model (tests shrink
# the models this way): TDMPC2_ARGS, DREAMERV3_ARGS, DIFFUSION_POLICY_ARGS (word-split).
# PYTHON (default python) runs `python -m tactic` and the card writer.
set -euo pipefail
data=${1:-data/maze}
ckpt=${2:-checkpoints/maze}
budget_min=${BASELINE_BUDGET_MIN:-35}
runs=${BASELINE_RUNS:-runs}
py=${PYTHON:-python}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
max_time=$(printf '00:%02d:%02d:00' $((budget_min / 60)) $((budget_min % 60)))
mkdir -p "$ckpt"

# the next version number CSVLogger would pick, made explicit so the run folder is known
next_version() {
  local n=0 d v
  for d in "$1"/version_*; do
    [ -d "$d" ] || continue
    v=${d##*_}
    [[ $v =~ ^[0-9]+$ ]] && [ "$v" -ge "$n" ] && n=$((v + 1))
  done
  echo "$n"
}

train() {  # model, shipped file name, extra fit arguments...
  local model=$1 file=$2
  shift 2
  if [ -f "$ckpt/$file" ]; then
    echo "$ckpt/$file exists: $model skipped"
    return
  fi
  local name="${model}_v1" version
  version=$(next_version "$runs/$name")
  local logger="{\"class_path\": \"lightning.pytorch.loggers.CSVLogger\", \"init_args\": {\"save_dir\": \"$runs\", \"name\": \"$name\", \"version\": $version}}"
  local cmd=("$py" -m tactic fit --config "$here/configs/maze/$model.yaml"
    --data.init_args.root "$data" --trainer.max_time "$max_time" --trainer.logger "$logger" "$@")
  local printed
  printed="OMP_NUM_THREADS=$OMP_NUM_THREADS $(printf '%q ' "${cmd[@]}")"
  echo "$printed"
  local t0 t1
  t0=$(date +%s)
  "${cmd[@]}"
  t1=$(date +%s)
  local run="$runs/$name/version_$version"
  local last="$run/checkpoints/last.ckpt"
  [ -f "$last" ] || { echo "no $last: the run saved no checkpoint" >&2; exit 1; }
  "$py" -c "import sys; from tactic.baselines.release import slim_baseline; slim_baseline(sys.argv[1], sys.argv[2])" \
    "$last" "$ckpt/$file.tmp"
  "$py" "$here/scripts/baseline_card.py" "$run" "$ckpt/$file.tmp" "$ckpt/${file%.ckpt}.md" \
    --command "${printed% }" --wall-s $((t1 - t0)) --budget "$budget_min min wall clock (max_time $max_time)"
  sed -i "1s|$file.tmp|$file|" "$ckpt/${file%.ckpt}.md"
  mv "$ckpt/$file.tmp" "$ckpt/$file"  # last: the finished checkpoint marks the model done
}

# shellcheck disable=SC2086  # the *_ARGS variables are word-split on purpose
train tdmpc2 tdmpc2_maze.ckpt --trainer.check_val_every_n_epoch null \
  --trainer.val_check_interval "${BASELINE_VAL_EVERY_TDMPC2:-200}" \
  --trainer.limit_val_batches "${BASELINE_VAL_BATCHES_TDMPC2:-20}" ${TDMPC2_ARGS:-}
# shellcheck disable=SC2086
train dreamerv3 dreamerv3_maze.ckpt --trainer.check_val_every_n_epoch null \
  --trainer.val_check_interval "${BASELINE_VAL_EVERY_DREAMERV3:-40}" \
  --trainer.limit_val_batches "${BASELINE_VAL_BATCHES_DREAMERV3:-8}" ${DREAMERV3_ARGS:-}
# shellcheck disable=SC2086
train diffusion_policy diffusion_policy_maze.ckpt --trainer.check_val_every_n_epoch 1 \
  ${DIFFUSION_POLICY_ARGS:-}
