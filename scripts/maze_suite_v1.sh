#!/usr/bin/env bash
# The redesigned Maze's ablation study (issue 14, item 6), one variant at a time in the order
# the claims need them: TACTIC, NoTac, TACTIC-L, NoTacNoMask, then the planner ablations.
# Each run is `tactic eval` on seeds 0-29 with the task's frozen planner settings
# (TaskSpec.planner: HybridConfig's defaults, docs/world_model.md "Tuning the learned terms'
# weights") and is resumable: rerun the same command to finish an interrupted run. Finished
# runs are copied into results/maze_v2/.
#   bash scripts/maze_suite_v1.sh                    # every variant
#   bash scripts/maze_suite_v1.sh tactic tactic-notac
set -euo pipefail
export OMP_NUM_THREADS=1
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(tactic tactic-notac tactic-l tactic-notacnomask
                                      tactic-nocasa tactic-noqp tactic-novalue)
for v in "${variants[@]}"; do
  tactic eval --task maze --controller "$v" --episodes 30 --seed 0 --workers 2 --threads 1 \
      --out "runs/maze_v2/$v"
  bash scripts/keep_results.sh "runs/maze_v2/$v" "results/maze_v2/$v"
done
