"""Jerk and success of a controller on the Maze over a few seeds, as one JSON line.

Measures the effect of planner changes on the smoothness of the executed joint-velocity
commands (``tactic.eval.metrics.mean_jerk``, rad/s^3, over the whole episode and excluding
its first second) together with the success rate and the time to completion of successes:

    OMP_NUM_THREADS=1 python scripts/jerk_sweep.py --controller tactic-k --seeds 0 1 2 3 4 \
        --steps 400
    OMP_NUM_THREADS=1 python scripts/jerk_sweep.py --w-smooth 0   # smoothing off (A/B)

``--w-smooth`` overrides ``MPPIConfig.w_smooth`` (cross-replan smoothing) where the code has
it; it is ignored (and reported as null) on code without the field.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

from tactic.eval.metrics import mean_jerk


def episode(
    controller: str,
    seed: int,
    steps: int,
    w_smooth: float | None,
    task: str = "maze",
    shaping: dict | None = None,
    hysteresis: float | None = None,
    accel_limit: float | None = None,
    mppi: dict | None = None,
) -> dict:
    """One seeded episode without images: the runner's record (SR, FV, FV-all, jerk)."""
    from tactic.envs import make
    from tactic.eval.runner import episode_record, run_episode
    from tactic.planners.controller import make_controller
    from tactic.planners.mppi import MPPIConfig

    cfg = MPPIConfig()
    if w_smooth is not None:
        cfg = dataclasses.replace(cfg, w_smooth=w_smooth)
    if mppi:
        cfg = dataclasses.replace(cfg, **mppi)
    if accel_limit is not None:
        cfg = dataclasses.replace(cfg, accel_limit=accel_limit)
    if hysteresis is not None:
        cfg = dataclasses.replace(cfg, contact_hysteresis=hysteresis)
    if shaping:
        cfg.shaping = dataclasses.replace(cfg.shaping, **shaping)
    env = make(task, seed=seed, images=False, max_steps=steps)
    policy = make_controller(controller, task=env.task, mppi=cfg)
    tr = run_episode(env, policy, seed)
    rec = episode_record(tr, env.task.control_dt, env.task.f_safe)
    a = tr.arrays()["actions"].astype(np.float64)
    rec["jerk_first10"] = mean_jerk(a[:12], env.task.control_dt)
    env.close()
    return rec


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="tactic-k")
    ap.add_argument("--task", default="maze")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--w-smooth", type=float, default=None)
    ap.add_argument("--hysteresis", type=float, default=None, help="contact_hysteresis, N")
    ap.add_argument("--accel-limit", type=float, default=None, help="accel_limit, rad/s^2")
    ap.add_argument(
        "--mppi", nargs="*", default=[], metavar="FIELD=VALUE",
        help="other MPPIConfig overrides (numbers), e.g. n_execute=2",
    )  # fmt: skip
    ap.add_argument(
        "--shaping",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="ShapingConfig overrides, e.g. force_continuous=1",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from tactic.planners.mppi import MPPIConfig

    w = args.w_smooth if "w_smooth" in {f.name for f in dataclasses.fields(MPPIConfig)} else None
    t0 = time.perf_counter()
    shaping = {}
    for item in args.shaping:
        k, v = item.split("=", 1)
        shaping[k] = bool(int(v)) if k == "force_continuous" else float(v)
    mppi = {}
    for item in args.mppi:
        k, v = item.split("=", 1)
        mppi[k] = int(v) if v.lstrip("-").isdigit() else float(v)
    eps = [
        episode(
            args.controller, s, args.steps, w, args.task, shaping, args.hysteresis,
            args.accel_limit, mppi,
        )  # fmt: skip
        for s in args.seeds
    ]
    succ = [e for e in eps if e["success"]]
    out = {
        "controller": args.controller,
        "task": args.task,
        "shaping": shaping,
        "hysteresis": args.hysteresis,
        "accel_limit": args.accel_limit,
        "mppi": mppi,
        "w_smooth": w,
        "seeds": args.seeds,
        "max_steps": args.steps,
        "sr": len(succ) / len(eps),
        "ttc_steps_successes": float(np.mean([e["steps"] for e in succ])) if succ else None,
        "fv_mean": float(np.mean([e["fv"] for e in eps])),
        "fv_all_mean": float(np.mean([e["fv_all"] for e in eps])),
        "jerk_mean": float(np.mean([e["jerk"] for e in eps])),
        "jerk_after_1s_mean": float(np.mean([e["jerk_after_1s"] for e in eps])),
        "jerk_first10_mean": float(np.mean([e["jerk_first10"] for e in eps])),
        "wall_s": round(time.perf_counter() - t0, 1),
        "episodes": eps,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
