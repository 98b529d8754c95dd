#!/usr/bin/env bash
# The redesigned Maze's learned models in the planner (issue 14): the gates on planning states of
# seeds the evaluation does not use, then TACTIC on the evaluation seeds 0-29 (paired with the
# TACTIC-K rows of scripts/run_maze_rerun.sh). Resumable: rerun to finish an interrupted run.
#   bash scripts/train_maze_v1.sh && bash scripts/eval_maze_v1.sh
set -euo pipefail
export OMP_NUM_THREADS=1
[ -s runs/gates_maze_v1.json ] || tactic bench world-model-gates --controller tactic --task maze \
    --seeds 100 101 102 103 --states 100 --candidates 10 --no-progress > runs/gates_maze_v1.json
tactic eval --task maze --controller tactic --episodes 30 --seed 0 --workers 2 --threads 1 \
    --out runs/maze_tactic_v1
