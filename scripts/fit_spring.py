"""Fit the planner's contact spring ``k_spr`` (N/m) from simulated Maze pushes.

Each push presses one taxel pad of the Gen3 into one spring-hinged Maze pole at a slow,
constant speed along the pad normal; ``k_spr`` is the least-squares slope of
``F - F_onset`` against the compression accumulated along the normal frozen at contact onset
(see :mod:`tactic.calibration`). Writes a JSON summary and a plot of the fit.

Run:  python scripts/fit_spring.py --pushes 48 --seed 0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository root, for the default outputs

log = logging.getLogger("fit_spring")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--pushes", type=int, default=48, help="simulated pushes (about 0.5 s of CPU each)"
    )
    p.add_argument("--seed", type=int, default=0, help="scenario seed")
    p.add_argument("--f-min", type=float, default=2.0, help="contact onset force f_min, N")
    p.add_argument("--speed", type=float, default=None, help="push speed along the normal, m/s")
    p.add_argument("--duration", type=float, default=None, help="length of each push, s")
    p.add_argument(
        "--out", type=Path, default=ROOT / "checkpoints" / "k_spr_maze.json", help="JSON result"
    )
    p.add_argument(
        "--plot", type=Path, default=ROOT / "docs" / "img" / "k_spr_fit.png", help="PNG plot"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    import sys

    import mujoco

    from tactic.calibration import PushConfig, fit_from_pushes

    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = PushConfig()
    if args.speed is not None:
        cfg.speed = args.speed
    if args.duration is not None:
        cfg.duration = args.duration
    t0 = time.perf_counter()
    res = fit_from_pushes(
        n_pushes=args.pushes,
        seed=args.seed,
        f_min=args.f_min,
        plot_path=args.plot,
        cfg=cfg,
        progress=True,
    )
    out = {
        "k_spr": res["k_spr"],  # N/m
        "rms": res["rms"],  # N
        "r2": res["r2"],
        "n": res["n"],
        "command": " ".join(["python", "scripts/fit_spring.py", *argv]),
        "task": "maze",
        "seed": args.seed,
        "push_config": dataclasses.asdict(cfg),
        "mujoco": mujoco.__version__,
        "seconds": round(time.perf_counter() - t0, 1),
        "plot": str(args.plot.resolve().relative_to(ROOT))
        if args.plot.resolve().is_relative_to(ROOT)
        else str(args.plot),
        **{k: v for k, v in res.items() if k not in ("k_spr", "rms", "r2", "n")},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    log.info(
        "k_spr = %.1f N/m (rms %.2f N, R^2 %.3f, %d samples from %d pushes); wrote %s and %s",
        res["k_spr"], res["rms"], res["r2"], res["n"], res["n_pushes"], args.out, args.plot,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
