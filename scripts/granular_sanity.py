"""Is Granular solved by doing nothing? Final Chamfer distances of trivial drivers.

Per seed, one episode of the task's full length (``max_steps``) with each driver: ``none``
(zero joint velocity), ``push`` (the scripted expert, :class:`tactic.data.push.PushToPile`)
and ``random-push`` (:class:`tactic.data.push.RandomPush`); the driver's own random stream is
seeded by the episode seed. Success is turned off (``success_chamfer=0``) so every episode
runs to the cap and the final distance is comparable.

    python scripts/granular_sanity.py --seeds 5 --drivers none,push

Prints JSON: per driver the initial and final Chamfer distances (m) per seed, and the
fraction of seeds below each candidate threshold.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--drivers", default="none,push,random-push")
    p.add_argument("--steps", type=int, default=None, help="control steps (task cap if unset)")
    p.add_argument("--thresholds", default="0.02,0.025,0.03,0.035,0.04")
    args = p.parse_args()
    from tactic import keys
    from tactic.data.drivers import DRIVERS
    from tactic.data.push import PushConfig
    from tactic.envs import make

    env = make("granular", seed=0, images=False, success_chamfer=0.0)
    steps = args.steps or env.cfg.max_steps
    out: dict = {"steps": steps, "solver": env.cfg.scene.solver,
                 "n_particles": env.n_particles, "drivers": {}}  # fmt: skip
    for name in args.drivers.split(","):
        rows = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            env.set_seed(seed)
            td = env.reset()
            drv = None
            if name != "none":
                drv = DRIVERS.make(name, cfg=PushConfig(), dt=env.cfg.control_dt)
                drv.reset(env, None, np.random.default_rng(seed))
            c0 = float(td.get(keys.GOAL_DIST))
            t0 = time.perf_counter()
            for _ in range(steps):
                u = torch.zeros(env.robot.n_dof) if drv is None else drv(td)
                td.set(keys.ACTION, u)
                td = env.step(td)["next"]
            rows.append({"seed": seed, "initial": c0, "final": float(td.get(keys.GOAL_DIST)),
                         "pushes": getattr(drv, "pushes", 0),
                         "given_up": getattr(drv, "given_up", 0),
                         "steps_per_s": steps / (time.perf_counter() - t0)})  # fmt: skip
            print(name, rows[-1], file=sys.stderr, flush=True)
        final = np.array([r["final"] for r in rows])
        out["drivers"][name] = {
            "episodes": rows,
            "final_mean": float(final.mean()),
            "below": {t: float((final <= float(t)).mean()) for t in args.thresholds.split(",")},
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
