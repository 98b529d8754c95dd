"""``tactic`` command line: one verb per module, each with ``main(argv) -> int``.

Examples:
    tactic render --task maze --seed 0 --out maze.png
    tactic bench kinematics
    tactic fit --help
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# verb -> (module, one-line help)
VERBS = {
    "demo": ("tactic.cli.demo", "run the full TACTIC controller in the Maze (shipped checkpoints)"),
    "fit": ("tactic.cli.fit", "train a model with LightningCLI (fit/validate/test/predict)"),
    "render": ("tactic.cli.render", "render one observation panel of a task"),
    "eval": ("tactic.cli.eval", "closed-loop evaluation of named controllers (SR, TTC, FV, jerk)"),
    "bench": ("tactic.cli.bench", "timing benchmarks (JSON on stdout)"),
    "collect": ("tactic.cli.collect", "record an offline dataset (expert + random-play episodes)"),
    "data": ("tactic.cli.data", "inspect datasets: info, stats, RRT free-vs-contact statistics"),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tactic",
        description="TACTIC: contact-centric whole-arm manipulation.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="verbs:\n" + "\n".join(f"  {v:<8} {h}" for v, (_, h) in VERBS.items()),
    )
    p.add_argument(
        "verb", choices=sorted(VERBS), metavar="verb", help="one of: " + ", ".join(VERBS)
    )
    p.add_argument(
        "args", nargs=argparse.REMAINDER, help="arguments of the verb (see tactic VERB -h)"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    parser = _parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    ns = parser.parse_args(argv[:1])
    module = importlib.import_module(VERBS[ns.verb][0])
    return int(module.main(argv[1:]) or 0)
