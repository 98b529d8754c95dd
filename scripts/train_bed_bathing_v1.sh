#!/usr/bin/env bash
# Bed Bathing's models with the Maze's recipe (issue 19): world model, goal scale, draft, value.
#   tactic collect --task bed-bathing --preset paper --workers 2 --out data/bed_bathing   # first
#   bash scripts/train_bed_bathing_v1.sh       # writes checkpoints/bed-bathing/*.ckpt
set -euo pipefail
exec bash "$(dirname "$0")/train_models_v1.sh" configs/bed_bathing checkpoints/bed-bathing \
    data/bed_bathing bed_bathing_
