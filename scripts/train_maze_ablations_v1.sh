#!/usr/bin/env bash
# The redesigned Maze's ablation models (issue 14, item 5): the NoTac and NoTacNoMask world
# models with the full model's recipe, data, seed and budget (configs/maze/*_v1.yaml), their
# goal-scale calibration and each one's own IQL value. Writes checkpoints/maze/*.ckpt.
#   tactic collect --task maze --preset paper --workers 2 --out data/maze     # first
#   bash scripts/train_maze_ablations_v1.sh        # both models side by side, 1 thread each
# Resumable at the granularity of a finished checkpoint: rerun to do what is missing.
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p checkpoints/maze runs
last() { ls -t "$1"/version_*/checkpoints/last.ckpt | head -1; }
slim() { python -c "import sys; from tactic.models.world_model import slim_checkpoint; slim_checkpoint(sys.argv[1], sys.argv[2])" "$1" "$2"; }
value_slim() { python -c "import sys, torch; c = torch.load(sys.argv[1], weights_only=True); torch.save({k: c[k] for k in ('state_dict', 'hyper_parameters', 'hparams_name', 'tactic_value_format', 'epoch', 'global_step', 'pytorch-lightning_version') if k in c}, sys.argv[2])" "$1" "$2"; }

one() {  # one ablation: world model -> goal scale -> value
  local name=$1
  local wm=checkpoints/maze/world_model_$name.ckpt
  if [ ! -f "$wm" ]; then
    /usr/bin/time -f "world_model_$name: %e s wall" \
      tactic fit --config configs/maze/world_model_${name}_v1.yaml
    slim "$(last runs/world_model_${name}_v1)" "$wm"
    tactic bench goal-scale --world-model "$wm" --data data/maze --write \
        > runs/goal_scale_${name}_v1.json
  fi
  if [ ! -f checkpoints/maze/value_iql_$name.ckpt ]; then
    /usr/bin/time -f "value_iql_$name: %e s wall" \
      tactic fit --config configs/maze/value_iql_${name}_v1.yaml
    value_slim "$(last runs/value_iql_${name}_v1)" checkpoints/maze/value_iql_$name.ckpt
  fi
}

one notac > runs/train_notac_v1.log 2>&1 &
a=$!
one notacnomask > runs/train_notacnomask_v1.log 2>&1 &
b=$!
ra=0; rb=0
wait $a || ra=$?
wait $b || rb=$?
echo "notac rc $ra, notacnomask rc $rb (logs: runs/train_*_v1.log)"
[ $ra -eq 0 ] && [ $rb -eq 0 ]
