#!/usr/bin/env bash
# The `small` Maze dataset (20 expert + 20 random-play episodes of up to 15 s at 64 x 64, 40 Hz)
# and the RRT free-vs-contact statistics over 100 layouts. About 20 min on 2 CPU cores.
# Resumable: rerun the same command and finished episodes are skipped.
set -euo pipefail
OUT=${1:-data/maze_small}
tactic collect --task maze --preset small --workers 2 --seed 0 --out "$OUT"
tactic data info "$OUT" --verify --plot "$OUT/info.png"
tactic data plan-stats --task maze --seeds 100 --first-seed 0 --out "$OUT/rrt_free_vs_contact.json"
