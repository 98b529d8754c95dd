"""Where in an episode the latent goal cost decides TACTIC's planning (issue 14's "why").

The gates (``tactic bench world-model-gates``) pool a few planning states per episode and
score the goal distance one horizon ahead. This script follows whole episodes instead: it
runs ``--controller`` closed loop on each seed, records a planning state every ``--every``
steps up to the step cap, replays ``--candidates`` of each state's candidate batch in the
simulator, and writes per state:

- ``ee_goal_m``: the end-effector distance to the goal at that state;
- ``decides``: the cost term with the largest total-variation effect on the MPPI weights
  (:func:`tactic.bench.gates.cost_influence` of that one state);
- ``tv_goal``, ``tv_ee_pos``: those two terms' effects;
- ``rho_goal_ee``: Spearman of c_goal with the kinematic position term over all N candidates
  (do the learned and the kinematic goal terms agree on the ranking?);
- ``rho_goal_true``, ``rho_ee_true``: Spearman of each with the replayed goal distance after H
  steps; ``rho_value_true`` and ``rho_total_true`` the same for the terminal value term and
  the planner's whole J (NaN where the planner has no value).

Then it summarises them by phase (the end effector near the goal, within ``--near`` m, or
farther) and plots the distance over the episode with the states c_goal decides marked.

    OMP_NUM_THREADS=1 python scripts/c_goal_phases.py --seeds 18 23 40 \\
        --out results/maze_v2/c_goal_phases.json --figure docs/img/c_goal_phases.png
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import torch


def state_rows(ep, outcomes, mppi, env_goal) -> list[dict]:
    from tactic.bench.gates import cost_influence, spearman

    rows = []
    for s, o in zip(ep.states, outcomes, strict=True):
        sc = s.scores
        inf = cost_influence([sc], mppi.cfg.temperature, mppi.cfg.normalize_costs)
        terms = {k: v for k, v in inf.items() if k != "states"}
        decides = max(terms, key=lambda k: terms[k]["tv"]["mean"])
        goal, ee = sc["full/goal"].double().numpy(), sc["full/ee_pos"].double().numpy()
        idx = o["idx"].numpy()
        rows.append(
            {
                "seed": s.seed,
                "step": s.step,
                "ee_goal_m": env_goal(s),
                "decides": decides,
                "tv_goal": terms["goal"]["tv"]["mean"],
                "tv_ee_pos": terms["ee_pos"]["tv"]["mean"],
                "rho_goal_ee": spearman(goal, ee),
                "rho_goal_true": spearman(goal[idx], o["goal_dist"]),
                "rho_ee_true": spearman(ee[idx], o["goal_dist"]),
                "rho_value_true": spearman(sc["full/value"].double().numpy()[idx], o["goal_dist"])
                if "full/value" in sc
                else float("nan"),
                "rho_total_true": spearman(sc["full/total"].double().numpy()[idx], o["goal_dist"]),
            }
        )
    return rows


def summarise(rows: list[dict], near: float) -> dict:
    from tactic.bench.gates import summarize

    out = {}
    for phase, keep in (("near", lambda r: r["ee_goal_m"] <= near),
                        ("far", lambda r: r["ee_goal_m"] > near),
                        ("all", lambda r: True)):  # fmt: skip
        sel = [r for r in rows if keep(r)]
        if not sel:
            continue
        dec = [r["decides"] for r in sel]
        out[phase] = {
            "states": len(sel),
            "decides": {t: dec.count(t) / len(sel) for t in sorted(set(dec))},
            **{k: summarize([r[k] for r in sel])
               for k in ("tv_goal", "tv_ee_pos", "rho_goal_ee", "rho_goal_true", "rho_ee_true",
                         "rho_value_true", "rho_total_true")},
        }  # fmt: skip
    return out


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = sorted({r["seed"] for r in rows})
    fig, axes = plt.subplots(len(seeds), 1, figsize=(7, 2.2 * len(seeds)), squeeze=False)
    for ax, seed in zip(axes[:, 0], seeds, strict=True):
        rs = [r for r in rows if r["seed"] == seed]
        t = np.array([r["step"] for r in rs]) / 40.0
        d = np.array([r["ee_goal_m"] for r in rs])
        g = np.array([r["decides"] == "goal" for r in rs])
        ax.plot(t, d, color="0.3", lw=1, label="end-effector distance to goal")
        ax.scatter(t[g], d[g], color="tab:red", s=12, zorder=3, label="c_goal decides")
        ax.set_ylabel("m")
        ax.set_title(f"seed {seed}", fontsize=9)
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="tactic")
    p.add_argument("--task", default="maze")
    p.add_argument("--seeds", type=int, nargs="+", required=True)
    p.add_argument("--every", type=int, default=20, help="record every k-th control step")
    p.add_argument("--candidates", type=int, default=10, help="replayed per state")
    p.add_argument("--near", type=float, default=0.15, help="m: the 'near the goal' phase")
    p.add_argument("--max-steps", type=int, default=None, help="default: the task's cap")
    p.add_argument("--out", required=True)
    p.add_argument("--figure")
    a = p.parse_args(argv)

    from tactic.bench.gates import record_states, replay_outcomes
    from tactic.envs import make
    from tactic.planners.controller import make_controller

    env = make(a.task, seed=a.seeds[0], images=True)
    ctrl = make_controller(a.controller, task=env.task)
    cap = a.max_steps or env.cfg.max_steps
    gen = torch.Generator().manual_seed(0)
    rows, episodes = [], []
    for seed in a.seeds:
        t0 = time.perf_counter()
        ep = record_states(env, ctrl, seed, n_states=cap // a.every + 1, every=a.every,
                           max_steps=cap)  # fmt: skip
        outcomes = replay_outcomes(env, ep, a.candidates, gen)

        def ee_goal(s):  # the end effector's distance to the goal at the recorded state
            s.snapshot.restore(env)
            return env.goal_error()[0]

        rows += state_rows(ep, outcomes, ctrl.mppi, ee_goal)
        episodes.append({"seed": seed, "success": ep.success, "steps": len(ep.actions),
                         "states": len(ep.states), "wall_s": time.perf_counter() - t0})  # fmt: skip
        print(json.dumps(episodes[-1]), flush=True)
    env.close()
    res = {
        "command": "python scripts/c_goal_phases.py " + " ".join(argv or sys.argv[1:]),
        "controller": a.controller,
        "task": a.task,
        "episodes": episodes,
        "near_m": a.near,
        "phases": summarise(rows, a.near),
        "rows": rows,
    }
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1)
    if a.figure:
        plot(rows, a.figure)
    print(json.dumps(res["phases"], indent=1))


if __name__ == "__main__":
    main()
