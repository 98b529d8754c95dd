"""How often is the straight way blocked on Tabletop Reach? Per seed, the straight joint-space
interpolation from the start to the goal configuration, and the cube carried on the straight
Cartesian line to its target (IK along the way), are checked for contact of the arm or the
cube with a block.

    python scripts/reach_stats.py --seeds 100

Prints JSON: the fraction of seeds whose straight lines collide, and layout statistics.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--first-seed", type=int, default=0)
    args = p.parse_args()
    from tactic.envs import make
    from tactic.envs.reach import BOX

    env = make("reach", seed=0, images=False)
    joint, ee, blocks, boxes, dist, heights = [], [], [], [], [], []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        env.set_seed(seed)
        env.reset()
        lay = env.layout
        joint.append(env.straight_line_collides("joint"))
        ee.append(env.straight_line_collides("ee"))
        used = np.flatnonzero(lay["obstacle_used"])
        blocks.append(len(used))
        boxes.append(sum(env.shapes[i] == BOX for i in used) / len(used))
        heights.extend(2 * lay["obstacle_size"][used, 2])
        dist.append(float(np.linalg.norm(lay["cube_target"] - lay["cube_start"])))
        print(f"seed {seed}: joint {joint[-1]}, cube line {ee[-1]}, blocks {blocks[-1]}",
              file=sys.stderr, flush=True)  # fmt: skip
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "first_seed": args.first_seed,
                "straight_joint_line_collides": float(np.mean(joint)),
                "straight_cube_line_collides": float(np.mean(ee)),
                "either_collides": float(np.mean(np.logical_or(joint, ee))),
                "blocks_mean": float(np.mean(blocks)),
                "box_share": float(np.mean(boxes)),
                "block_height_m": [float(np.min(heights)), float(np.max(heights))],
                "cube_start_target_distance_m_mean": float(np.mean(dist)),
                "command": f"python scripts/reach_stats.py --seeds {args.seeds}"
                + (f" --first-seed {args.first_seed}" if args.first_seed else ""),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
