"""Per-step latency of several controllers, interleaved in one process (docs/benchmarks.md,
"Baseline controllers' per-step latency").

``tactic bench controller`` times one controller per process; on a shared machine whose load
changes from minute to minute, controllers timed one after another do not see the same load,
and their ratios drift. Here every controller gets its own seeded episode
(:class:`tactic.bench.planner.ControllerBench`) and they take turns: ``--rounds`` rounds of
``--block`` control steps each, so each one's steps are spread over the same window. Those
listed in ``--untrained`` (default: the controllers whose checkpoints are not shipped) run on
the untrained model of their ``configs/maze/`` config (:mod:`tactic.bench.untrained`):
latency only.

    OMP_NUM_THREADS=1 nice -n 10 python scripts/bench_controllers.py --task maze \\
        --rounds 5 --block 8 > bench_controllers.json

Prints JSON: the machine, each controller's figures (those of ``tactic bench controller``)
and the ratios of its call and whole-step medians to the ``--reference`` controller's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

DEFAULT = ["tactic", "tactic-k", "diffusion-policy", "tdmpc2", "tdmpc2-cpu", "dreamerv3"]


def main() -> None:
    from tactic.cli.options import positive_int

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="maze")
    p.add_argument("--controllers", nargs="+", default=DEFAULT)
    p.add_argument(
        "--untrained",
        nargs="*",
        default=None,
        help="controllers timed untrained (default: tdmpc2, tdmpc2-cpu, dreamerv3)",
    )
    p.add_argument("--rounds", type=positive_int, default=5)
    p.add_argument(
        "--block", type=positive_int, default=8, help="control steps per controller per turn"
    )
    p.add_argument("--reference", default="tactic", help="the ratios' denominator")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoints", default=None, help="as tactic bench controller's")
    args = p.parse_args()

    from tactic.bench.planner import ControllerBench
    from tactic.bench.timing import machine
    from tactic.bench.untrained import UNTRAINED
    from tactic.cli.options import checkpoint_dir

    untrained = set(UNTRAINED) if args.untrained is None else set(args.untrained)
    if args.untrained is not None and (stray := sorted(untrained - set(args.controllers))):
        p.error(f"--untrained names controllers not in --controllers: {', '.join(stray)}")
    with checkpoint_dir(args.checkpoints):
        benches = {
            name: ControllerBench(name, args.seed, args.task, untrained=name in untrained)
            for name in args.controllers
        }
    try:
        for _ in range(args.rounds):
            for bench in benches.values():
                bench.run(args.block)
    finally:
        for bench in benches.values():
            bench.close()
    results = {name: b.result() for name, b in benches.items()}
    ref = results.get(args.reference)
    if ref is not None:
        for r in results.values():
            r["call_median_vs_reference"] = r["call_median_ms"] / ref["call_median_ms"]
            r["control_step_median_vs_reference"] = (
                r["control_step_median_ms"] / ref["control_step_median_ms"]
            )
    repo = Path(__file__).resolve().parents[1]
    commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()  # fmt: skip
    out = {
        "benchmark": "controllers-interleaved",
        "machine": machine(),
        "commit": commit or None,
        "task": args.task,
        "rounds": args.rounds,
        "block": args.block,
        "reference": args.reference,
        "results": results,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
