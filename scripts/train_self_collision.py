"""Train the learned self-collision model and write its checkpoint.

Labels configurations with MuJoCo (``mj_geomDistance`` on the arm's collision hulls), fits
``tactic.planners.collision.SelfCollisionNet`` (``tactic.models.self_collision``) and saves the
checkpoint (default: overwrite the shipped ``self_collision_<robot>.pt`` where
``tactic.checkpoints.resolve_checkpoint`` finds it); prints the validation metrics as JSON.

Run:  python scripts/train_self_collision.py --samples 200000 --epochs 60 --seed 0
"""

from __future__ import annotations

import argparse
import json
import logging

import torch

from tactic.checkpoints import SHIPPED, resolve_checkpoint
from tactic.models.self_collision import train_self_collision
from tactic.planners.collision import checkpoint_role
from tactic.robots import DEFAULT_ROBOT, load_robot


def main(args: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default=DEFAULT_ROBOT, help="registered robot name")
    parser.add_argument(
        "--samples", type=int, default=200_000, help="training configurations (+10%% validation)"
    )
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="checkpoint path (default: shipped one)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    opts = parser.parse_args(args)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    torch.set_num_threads(opts.threads)
    out = opts.out
    if out is None:
        role = checkpoint_role(opts.robot)
        out = resolve_checkpoint(None, role, required=False) if role in SHIPPED else None
        if out is None:
            parser.error(f"no shipped self-collision checkpoint for {opts.robot!r}: pass --out")
    metrics = train_self_collision(
        load_robot(opts.robot), opts.samples, opts.epochs, opts.seed, out_path=out
    )
    print(json.dumps({"checkpoint": str(out), **metrics}, indent=2))
    return metrics


if __name__ == "__main__":
    main()
