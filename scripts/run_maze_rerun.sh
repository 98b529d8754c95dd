#!/usr/bin/env bash
# The redesigned Maze's rerun (docs/results.md): sanity baselines and the TACTIC-K variants on
# 30 seeds with the task's 60 s cap, then TACTIC-K with the 22-pad hardware skin for its
# sensed share. Resumable: rerun the same command to finish an interrupted run.
set -euo pipefail
export OMP_NUM_THREADS=1
tactic eval --suite maze-sanity --task maze --episodes 30 --seed 0 --workers 2 --threads 1 \
    --out runs/maze_sanity
tactic eval --task maze --controller tactic-k --skin kinova-22 --episodes 30 --seed 0 \
    --workers 2 --threads 1 --out runs/maze_k_kinova22
