"""``tactic demo``: the full TACTIC controller in a few seeded Maze episodes.

    tactic demo                      # 2 episodes, shipped checkpoints, outputs in demo/
    tactic demo --episodes 5 --out /tmp/demo --controller tactic-k

Loads the shipped checkpoints from ``checkpoints/`` (world model, draft model, IQL value,
self-collision classifier), prints the SR / TTC / FV table, and writes the force and
goal-distance plot and a short video of the first episode (with the taxel-force overlay).
"""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="tactic demo",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--controller", default="tactic")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=1000, help="first seed (held-out layouts)")
    p.add_argument("--max-steps", type=int, default=400, help="episode limit (10 s at 40 Hz)")
    p.add_argument("--out", default="demo")
    p.add_argument("--no-video", action="store_true")
    args = p.parse_args(argv)
    from tactic.cli import eval as eval_cli

    eval_args = [
        "--task",
        "maze",
        "--controller",
        args.controller,
        "--episodes",
        str(args.episodes),
        "--seed",
        str(args.seed),
        "--out",
        args.out,
        "--max-steps",
        str(args.max_steps),
    ]
    if not args.no_video:
        eval_args.append("--video")
    rc = eval_cli.main(eval_args)
    print(
        f"\noutputs in {args.out}/: results.json, episodes.csv, *_forces.png"
        + ("" if args.no_video else ", *.mp4")
    )
    return rc
