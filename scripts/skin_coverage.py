"""How much of the arm's contact force a skin layout senses, in controller-driven Maze episodes.

For each skin layout, runs seeded Maze episodes (images off) with a controller and sums, per
step, every arm-vs-world contact's normal force from MuJoCo (``mj_contactForce``) per arm body,
split into the part a pad senses and the part no pad covers (:attr:`tactic.envs.skin.Skin.
body_force`). Prints one JSON object per layout: the sensed fraction of all contact force,
per-link force shares and sensed fractions, and the distribution of the number of active
taxels (``f > f_min``) and of safety-QP constraints (taxels at ``f >= F_safe``) per step, plus
the planner's mean time per control step.

    OMP_NUM_THREADS=1 python scripts/skin_coverage.py --layouts kinova-22 sim --seeds 0 1 2 3 4 \\
        --steps 300
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _histogram(counts: list[int]) -> dict[int, int]:
    values, n = np.unique(counts, return_counts=True)
    return {int(v): int(c) for v, c in zip(values, n, strict=True)}


def run_layout(layout: str, controller: str, seeds: list[int], steps: int) -> dict:
    from tactic.envs import make
    from tactic.envs.skin import contact_force_shares
    from tactic.planners.controller import make_controller
    from tactic.robots import load_robot

    body_force, n_active, n_violating, plan_s, successes = [], [], [], 0.0, 0
    n_steps = 0
    for seed in seeds:
        env = make("maze", seed=seed, images=False, skin_layout=layout)
        policy = make_controller(controller, robot=load_robot(env.robot.name, skin=layout))
        shaping = policy.mppi.cfg.shaping
        env.set_seed(seed)
        td = env.reset()
        policy.reset(env.goal_observation() if policy.needs_goal_observation else None)
        names = [env.model.body(b).name for b in range(env.model.nbody)]
        for _ in range(steps):
            t0 = time.perf_counter()
            td = policy(td)
            plan_s += time.perf_counter() - t0
            td = env.step(td)["next"]
            n_steps += 1
            body_force.append(env.skin.body_force.copy())
            f = td.get(("observation", "tactile")).numpy()
            n_active.append(int((f > shaping.f_min).sum()))
            n_violating.append(int((f >= shaping.f_safe).sum()))
            if td.get("done").item():
                successes += bool(td.get(("info", "success")).item())
                break
        env.close()
    shares = contact_force_shares(np.stack(body_force), names)
    return {
        "layout": layout,
        "n_taxels": env.robot.n_taxels,
        "controller": controller,
        "seeds": seeds,
        "steps": n_steps,
        "successes": successes,
        **shares,
        "active_taxels_per_step": _histogram(n_active),
        "qp_constraints_per_step": _histogram(n_violating),
        "plan_ms_per_step": 1e3 * plan_s / n_steps,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=["kinova-22", "sim"])
    parser.add_argument("--controller", default="tactic-k")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args(argv)
    for layout in args.layouts:
        print(json.dumps(run_layout(layout, args.controller, args.seeds, args.steps)), flush=True)


if __name__ == "__main__":
    main()
