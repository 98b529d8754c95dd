"""How often does the Maze need contact? Straight joint-space interpolation from the start
to the goal configuration (an IK solution of the target) is checked for arm-pole contact.

    python scripts/maze_stats.py --seeds 100 [--dynamic]

Prints JSON: the fraction of seeds whose straight line collides, and layout statistics.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--dynamic", action="store_true")
    args = p.parse_args()
    from tactic.envs import make

    env = make("maze-dynamic" if args.dynamic else "maze", seed=0, images=False)
    hits, poles, dist = [], [], []
    for seed in range(args.seeds):
        env.set_seed(seed)
        env.reset()
        hits.append(env.straight_line_collides())
        poles.append(int((~env.layout["dropped"]).sum()))
        dist.append(env.goal_error()[0])
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "dynamic": args.dynamic,
                "straight_line_collides": float(np.mean(hits)),
                "poles_mean": float(np.mean(poles)),
                "start_goal_distance_m_mean": float(np.mean(dist)),
                "command": f"python scripts/maze_stats.py --seeds {args.seeds}"
                + (" --dynamic" if args.dynamic else ""),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
