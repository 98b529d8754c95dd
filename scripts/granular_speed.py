"""Control steps per second of Granular while the scripted pusher pushes (no images).

The first ``--steps`` control steps of seed 0 with the ``push`` driver, per configuration
(``solver:timestep:n_particles``), the configurations interleaved ``--repeats`` times so a
drifting machine load hits them alike.

    python scripts/granular_speed.py --configs CG:0.001:200 Newton:0.001:200 CG:0.0025:200

Prints JSON: per configuration the steps/s of each repeat and the final Chamfer distance.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--configs", nargs="+", default=["CG:0.001:200", "Newton:0.001:200"])
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    from tactic import keys
    from tactic.data.push import PushToPile
    from tactic.envs import make

    out: dict = {}
    for _ in range(args.repeats):
        for spec in args.configs:
            solver, dt, n = spec.split(":")
            env = make("granular", seed=0, images=False, solver=solver, timestep=float(dt),
                       n_particles=int(n), success_chamfer=0.0)  # fmt: skip
            td = env.reset()
            drv = PushToPile(dt=env.cfg.control_dt)
            drv.reset(env, None, np.random.default_rng(0))
            t0 = time.perf_counter()
            for _ in range(args.steps):
                td = env.step(td.set(keys.ACTION, drv(td)))["next"]
            rate = args.steps / (time.perf_counter() - t0)
            row = out.setdefault(spec, {"steps_per_s": []})
            row["steps_per_s"].append(rate)
            row["chamfer"] = float(td.get(keys.GOAL_DIST))
            env.close()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
