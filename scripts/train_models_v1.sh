#!/usr/bin/env bash
# A task's learned models with the redesigned Maze's recipe: world model, goal-scale
# calibration, draft, value (slim copies in CKPT_DIR). Resumable at the granularity of a
# finished checkpoint: rerun to do what is missing.
#   bash scripts/train_models_v1.sh CONFIG_DIR CKPT_DIR DATA RUN_PREFIX
#   bash scripts/train_models_v1.sh configs/maze checkpoints/maze data/maze ""     # = train_maze_v1.sh
#   bash scripts/train_models_v1.sh configs/bed_bathing checkpoints/bed-bathing data/bed_bathing bed_bathing_
# RUN_PREFIX is the prefix of the configs' CSV logger names (runs/<prefix>world_model_cpu_v1).
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
cfg=$1 ckpt=$2 data=$3 prefix=${4:-}
mkdir -p "$ckpt"
last() { ls -t "$1"/version_*/checkpoints/last.ckpt | head -1; }
slim() { python -c "import sys; from tactic.models.world_model import slim_checkpoint; slim_checkpoint(sys.argv[1], sys.argv[2])" "$1" "$2"; }
if [ ! -f "$ckpt/world_model_cpu.ckpt" ]; then
  tactic fit --config "$cfg/world_model_cpu_v1.yaml"
  slim "$(last "runs/${prefix}world_model_cpu_v1")" "$ckpt/world_model_cpu.ckpt"
  tactic bench goal-scale --world-model "$ckpt/world_model_cpu.ckpt" --data "$data" \
      --write > "runs/${prefix}goal_scale_v1.json"
fi
if [ ! -f "$ckpt/draft_cpu.ckpt" ]; then
  tactic fit --config "$cfg/draft_cpu_v1.yaml"
  slim "$(last "runs/${prefix}draft_cpu_v1")" "$ckpt/draft_cpu.ckpt"
fi
if [ ! -f "$ckpt/value_iql.ckpt" ]; then
  tactic fit --config "$cfg/value_iql_v1.yaml"
  # weights, hyper-parameters and the value format only (no optimizer state: 20.6 -> 7.9 MB)
  python -c "import sys, torch; c = torch.load(sys.argv[1], weights_only=True); torch.save({k: c[k] for k in ('state_dict', 'hyper_parameters', 'hparams_name', 'tactic_value_format', 'epoch', 'global_step', 'pytorch-lightning_version') if k in c}, sys.argv[2])" "$(last "runs/${prefix}value_iql_v1")" "$ckpt/value_iql.ckpt"
fi
