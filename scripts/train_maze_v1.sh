#!/usr/bin/env bash
# The redesigned Maze's models (issue 14): world model, goal-scale calibration, draft, value,
# on the paper-preset dataset data/maze. Writes checkpoints/maze/*.ckpt (slim copies).
#   tactic collect --task maze --preset paper --workers 2 --out data/maze     # first
#   bash scripts/train_maze_v1.sh
set -euo pipefail
exec bash "$(dirname "$0")/train_models_v1.sh" configs/maze checkpoints/maze data/maze ""
