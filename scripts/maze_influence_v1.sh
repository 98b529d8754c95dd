#!/usr/bin/env bash
# Which cost term decides the planner's weighting, per variant (issue 14, item 6), on the
# redesigned Maze's planning states of seeds the evaluation does not use (100-103), 100
# states each variant, no replays (--candidates 0). Writes runs/influence_v1/<variant>.json.
#   bash scripts/maze_influence_v1.sh [variant ...]     # default: every Maze variant
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p runs/influence_v1
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(tactic-k tactic tactic-l tactic-novalue tactic-notac tactic-notacnomask)
for v in "${variants[@]}"; do
  out=runs/influence_v1/$v.json
  [ -s "$out" ] && continue
  tactic bench world-model-gates --controller "$v" --task maze --seeds 100 101 102 103 \
      --states 100 --candidates 0 --no-progress > "$out.tmp" && mv "$out.tmp" "$out"
done
python - "${variants[@]}" <<'PY'
import json, sys
print("| variant | states | term: share of states it decides (mean TV) |")
print("|---|---|---|")
for v in sys.argv[1:]:
    r = json.load(open(f"runs/influence_v1/{v}.json"))["results"]["influence"]
    terms = sorted((k for k in r if k != "states"), key=lambda k: -r[k]["decides"])
    cells = ", ".join(f"{k} {100 * r[k]['decides']:.0f} % ({r[k]['tv']['mean']:.2f})" for k in terms)
    print(f"| {v} | {r['states']} | {cells} |")
PY
