"""Train the learned self-collision model and write its checkpoint.

Labels configurations with MuJoCo (``mj_geomDistance`` on the arm's collision hulls), fits
``tactic.planners.collision.SelfCollisionNet`` and saves the checkpoint (default: the shipped
``checkpoints/self_collision_kinova3.pt``); prints the validation metrics as JSON.

Run:  python scripts/train_self_collision.py --samples 200000 --epochs 60 --seed 0
"""

from __future__ import annotations

import argparse
import json
import logging

import torch

from tactic.planners.collision import default_checkpoint, train_self_collision
from tactic.robots import load_robot


def main(args: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="kinova3", help="registered robot name")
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
    out = opts.out or default_checkpoint(opts.robot)
    metrics = train_self_collision(
        load_robot(opts.robot), opts.samples, opts.epochs, opts.seed, out_path=out
    )
    print(json.dumps({"checkpoint": str(out), **metrics}, indent=2))
    return metrics


if __name__ == "__main__":
    main()
