#!/usr/bin/env bash
# Closed-loop tuning of the learned terms' weights on the Maze (issue 14, item 4): TACTIC on
# the five tuning seeds 100-104 (not evaluation seeds) at the defaults (w_goal 10, lambda_V
# 0.1) and at points between the defaults and the offline sweep's choice (which failed in
# closed loop). One `tactic eval` run folder per point under ${OUT:-runs/tune_cl_v1}; each is
# resumable. Prints one summary line per point (scripts/compare_runs.py pairs them by seed).
# The rule, fixed before the runs: a point replaces the defaults only if it solves more of the
# five seeds; at equal successes the defaults stay (five seeds cannot separate FV differences,
# and a change of weights means rerunning every variant of the study).
#   bash scripts/maze_tune_closed_loop_v1.sh
set -euo pipefail
export OMP_NUM_THREADS=1
out=${OUT:-runs/tune_cl_v1}
points=("default:" "value10:--set hybrid.lambda_v=1" "value100:--set hybrid.lambda_v=10"
        "goal4_value100:--set hybrid.w_goal=40 --set hybrid.lambda_v=10")
for p in "${points[@]}"; do
  name=${p%%:*} sets=${p#*:}
  # shellcheck disable=SC2086
  python -m tactic eval --task maze --controller tactic --episodes 5 --seed 100 --workers 2 \
      --threads 1 $sets --out "$out/$name" > "$out.$name.log" 2>&1 || { cat "$out.$name.log"; exit 1; }
  tail -1 "$out.$name.log" | sed "s/^/$name /"
done
