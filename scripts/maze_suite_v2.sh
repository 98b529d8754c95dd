#!/usr/bin/env bash
# The redesigned Maze's 30/60-seed suite (issue 14), one variant at a time, run from a checkout
# of the frozen snapshot the kept records come from (9df554a: the records carry its source
# hash, so every variant is compared on the same code), then kept in results/maze_v2/<label>.
#   git worktree add /tmp/snap 9df554a
#   bash scripts/maze_suite_v2.sh /tmp/snap tactic-nocasa:30 tactic-notacnomask:30 \
#       tactic-novalue:30 tactic@maze-dynamic:30
# An argument is CONTROLLER[@TASK]:EPISODES (seeds 0..EPISODES-1; TASK default maze). Resumable:
# a finished episode is not rerun (rerun the same command after an interruption).
# RUNS (default runs/maze_v2) and KEEP (default results/maze_v2) name the folders; WORKERS
# (default 2) the episode workers, one torch thread each.
set -euo pipefail
snap=$(cd "$1" && pwd)
shift
here=$(cd "$(dirname "$0")/.." && pwd)
runs=$(mkdir -p "${RUNS:-runs/maze_v2}" && cd "${RUNS:-runs/maze_v2}" && pwd)
keep=${KEEP:-results/maze_v2}
py=${PYTHON:-python}
export OMP_NUM_THREADS=1
for arg in "$@"; do
  label=${arg%%:*} n=${arg##*:}
  ctrl=${label%%@*} task=maze
  [[ $label == *@* ]] && task=${label#*@}
  # python -m from inside the snapshot imports the snapshot's package, not this checkout's
  (cd "$snap" && "$py" -m tactic eval --task "$task" --controller "$ctrl" --episodes "$n" --seed 0 \
      --workers "${WORKERS:-2}" --threads 1 --out "$runs/$label")
  bash "$here/scripts/keep_results.sh" "$runs/$label" "$keep/$label"
done
