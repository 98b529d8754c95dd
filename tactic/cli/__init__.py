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
    "demo": ("tactic.cli.demo", "run the full TACTIC controller in the Maze (a few episodes)"),
    "fit": ("tactic.cli.fit", "train a model with LightningCLI (fit/validate/test/predict)"),
    "render": ("tactic.cli.render", "render one observation panel of a task"),
    "eval": ("tactic.cli.eval", "closed-loop evaluation of named controllers (SR, TTC, FV, jerk)"),
    "bench": ("tactic.cli.bench", "timing benchmarks (JSON on stdout)"),
    "collect": ("tactic.cli.collect", "record an offline dataset (expert + random-play episodes)"),
    "data": ("tactic.cli.data", "inspect datasets: info, stats, RRT free-vs-contact statistics"),
    "skin": ("tactic.cli.skin", "tactile skin: driver, board simulator, calibration, benchmark"),
    "run": ("tactic.cli.run", "run a controller on a robot (mujoco or kinova) at 40 Hz"),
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


class _CurrentStderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is at the time of the record (tests and
    notebooks swap it; a handler bound to the stream of its first call would write to a
    closed file)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:  # StreamHandler.__init__ assigns it
        pass


def _log_to_stderr() -> None:
    root = logging.getLogger()
    if not any(isinstance(h, _CurrentStderr) for h in root.handlers):
        handler = _CurrentStderr()
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(handler)
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.INFO)
    # Lightning gives its loggers their own handler on the stderr of import time when the root
    # had none then; route them through the root's instead (one format, the current stderr)
    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        lg = logging.getLogger(name)
        for h in list(lg.handlers):
            if type(h) is logging.StreamHandler:
                lg.removeHandler(h)
        lg.propagate = True


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    _log_to_stderr()
    parser = _parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    ns = parser.parse_args(argv[:1])
    module = importlib.import_module(VERBS[ns.verb][0])
    return int(module.main(argv[1:]) or 0)
