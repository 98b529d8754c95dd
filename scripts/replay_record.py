"""Record a controller's actions on one episode's observations, or check a new version against them.

Behaviour-preserving refactors are checked this way: ``record`` drives one seeded Maze episode
with a controller and saves every observation it saw and the action it chose; ``check`` feeds
the recorded observations (in order, so the controller's internal state follows the same
history) to the current code's controller and prints, as JSON, the largest absolute action
difference per step. The recording holds tensors only (``torch.load(weights_only=True)``).

    python scripts/replay_record.py record --controller tactic-k --steps 40 --out rec_k.pt
    python scripts/replay_record.py check rec_k.pt
    python scripts/replay_record.py check rec_k.pt --mppi w_smooth=0
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import torch
from tensordict import TensorDict


def _commit() -> str:
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True)
    return out.stdout.decode().strip()


def record(controller: str, steps: int, seed: int, out: Path) -> dict:
    from tactic.envs import make
    from tactic.planners.controller import make_controller

    policy = make_controller(controller)
    images = controller != "tactic-k" and not controller.startswith("tactic-k-")
    env = make("maze", seed=seed, images=images)
    env.set_seed(seed)
    td = env.reset()
    goal = env.goal_observation() if policy.needs_goal_observation else None
    policy.reset(goal)
    obs, actions = [], []
    for _ in range(steps):
        obs.append(td.clone().to_dict())
        td = policy(td)
        actions.append(td.get("action").clone())
        td = env.step(td)["next"]
        if td.get("done").item():
            break
    env.close()
    rec = {
        "controller": controller,
        "seed": seed,
        "commit": _commit(),
        "goal": goal.to_dict() if goal is not None else None,
        "observations": obs,
        "actions": torch.stack(actions),
    }
    torch.save(rec, out)
    return {"recorded_steps": len(actions), "out": str(out), "commit": rec["commit"]}


def check(path: Path, mppi: dict | None = None) -> dict:
    from tactic.planners.controller import make_controller
    from tactic.planners.mppi import MPPIConfig

    rec = torch.load(path, weights_only=True)
    options = {"mppi": MPPIConfig(**mppi)} if mppi else {}
    policy = make_controller(rec["controller"], **options)
    goal = rec["goal"]
    policy.reset(TensorDict(goal, batch_size=[]) if goal is not None else None)
    diffs = []
    for o, a_ref in zip(rec["observations"], rec["actions"], strict=True):
        a = policy(TensorDict(o, batch_size=[])).get("action")
        diffs.append(float((a - a_ref).abs().max()))
    return {
        "controller": rec["controller"],
        "seed": rec["seed"],
        "recorded_at": rec["commit"],
        "checked_at": _commit(),
        "mppi_overrides": mppi or {},
        "steps": len(diffs),
        "max_abs_action_diff": max(diffs),
        "max_abs_action_diff_per_step": diffs,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--controller", default="tactic-k")
    r.add_argument("--steps", type=int, default=40)
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("check")
    c.add_argument("path", type=Path)
    c.add_argument(
        "--mppi",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="MPPIConfig overrides, e.g. w_smooth=0 to switch off a later, intended change",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.cmd == "record":
        res = record(args.controller, args.steps, args.seed, args.out)
    else:
        res = check(args.path, {k: float(v) for k, v in (a.split("=", 1) for a in args.mppi)})
    print(json.dumps(res))


if __name__ == "__main__":
    main()
