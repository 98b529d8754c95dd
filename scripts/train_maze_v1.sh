#!/usr/bin/env bash
# The redesigned Maze's models (issue 14): world model, goal-scale calibration, draft, value,
# on the paper-preset dataset data/maze. Writes checkpoints/maze/*.ckpt (slim copies).
#   tactic collect --task maze --preset paper --workers 2 --out data/maze     # first
#   bash scripts/train_maze_v1.sh
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
mkdir -p checkpoints/maze
last() { ls -t "$1"/version_*/checkpoints/last.ckpt | head -1; }
slim() { python -c "import sys; from tactic.models.world_model import slim_checkpoint; slim_checkpoint(sys.argv[1], sys.argv[2])" "$1" "$2"; }
if [ ! -f checkpoints/maze/world_model_cpu.ckpt ]; then
  tactic fit --config configs/maze/world_model_cpu_v1.yaml
  slim "$(last runs/world_model_cpu_v1)" checkpoints/maze/world_model_cpu.ckpt
  tactic bench goal-scale --world-model checkpoints/maze/world_model_cpu.ckpt --data data/maze \
      --write > runs/goal_scale_v1.json
fi
if [ ! -f checkpoints/maze/draft_cpu.ckpt ]; then
  tactic fit --config configs/maze/draft_cpu_v1.yaml
  slim "$(last runs/draft_cpu_v1)" checkpoints/maze/draft_cpu.ckpt
fi
if [ ! -f checkpoints/maze/value_iql.ckpt ]; then
  tactic fit --config configs/maze/value_iql_v1.yaml
  # weights, hyper-parameters and the value format only (no optimizer state: 20.6 -> 7.9 MB)
  python -c "import sys, torch; c = torch.load(sys.argv[1], weights_only=True); torch.save({k: c[k] for k in ('state_dict', 'hyper_parameters', 'hparams_name', 'tactic_value_format', 'epoch', 'global_step', 'pytorch-lightning_version') if k in c}, sys.argv[2])" "$(last runs/value_iql_v1)" checkpoints/maze/value_iql.ckpt
fi
