"""A strip of Granular's top-down observation camera under the scripted pusher.

Seed ``--seed``, success turned off: the start, after 7.5 s, after 30 s, and the goal
observation (the particles on the target pile), side by side.

    python scripts/granular_picture.py --seed 0 --size 128 --out docs/img/granular.png

Prints the Chamfer distance (m) at the end.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    from PIL import Image

    from tactic import keys
    from tactic.data.push import PushToPile
    from tactic.envs import make

    env = make("granular", seed=args.seed, images=True, image_size=args.size, success_chamfer=0.0)
    td = env.reset()
    frames = [td.get(keys.RGB).numpy()]
    drv = PushToPile(dt=env.cfg.control_dt)
    drv.reset(env, None, np.random.default_rng(args.seed))
    for t in range(env.cfg.max_steps):
        td = env.step(td.set(keys.ACTION, drv(td)))["next"]
        if t + 1 in (300, env.cfg.max_steps):
            frames.append(td.get(keys.RGB).numpy())
    frames.append(env.goal_observation().get(keys.RGB).numpy())
    Image.fromarray(np.concatenate(frames, 1)).save(args.out)
    print(f"final Chamfer distance {float(td.get(keys.GOAL_DIST)):.4f} m")


if __name__ == "__main__":
    main()
