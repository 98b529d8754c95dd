"""Paired-by-seed comparison of two controllers from two `tactic eval` run folders.

    python scripts/compare_runs.py RUN_A CONTROLLER_A RUN_B CONTROLLER_B

Prints, over the seeds both finished: each side's SR / TTC / FV / FV-all, and A - B with a
paired bootstrap 95 % interval (``tactic.eval.metrics.paired_difference``).
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np

from tactic.eval.metrics import paired_difference


def rows(run: Path, controller: str) -> list[dict]:
    """Finished episodes of ``controller`` in ``run`` (episode JSONs, or episodes.csv)."""
    folder = run / "episodes" / controller
    if folder.is_dir():
        out = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    else:
        with open(run / "episodes.csv") as f:
            out = [r for r in csv.DictReader(f) if r["controller"] == controller]
    for r in out:
        r["seed"] = int(r["seed"])
        r["success"] = str(r["success"]) in ("True", "true", "1")
        for k in ("fv", "fv_all", "steps"):
            r[k] = float(r[k])
    return out


def main(run_a: str, ctrl_a: str, run_b: str, ctrl_b: str) -> None:
    a, b = rows(Path(run_a), ctrl_a), rows(Path(run_b), ctrl_b)
    seeds = sorted({r["seed"] for r in a} & {r["seed"] for r in b})
    a = [r for r in a if r["seed"] in seeds]
    b = [r for r in b if r["seed"] in seeds]
    print(f"{len(seeds)} paired seeds: {seeds}")
    for name, rs in ((ctrl_a, a), (ctrl_b, b)):
        sr = np.mean([r["success"] for r in rs])
        ttc = [r["steps"] * 0.025 for r in rs if r["success"]]
        fv, fv_all = np.mean([r["fv"] for r in rs]), np.mean([r["fv_all"] for r in rs])
        ttc_s = np.mean(ttc) if ttc else float("nan")
        print(f"{name}: SR {100 * sr:.1f} %, TTC {ttc_s:.1f} s, FV {fv:.1f}, FV-all {fv_all:.1f}")
    for r in a + b:
        r["sr"] = float(r["success"])
    for key in ("sr", "fv", "fv_all"):
        m, lo, hi, n = paired_difference(a, b, key)
        print(f"{ctrl_a} - {ctrl_b} {key}: {m:+.2f} [{lo:+.2f}, {hi:+.2f}] (n = {n})")


if __name__ == "__main__":
    main(*sys.argv[1:5])
