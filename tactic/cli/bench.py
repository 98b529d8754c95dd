"""``tactic bench``: timing benchmarks, printed as JSON.

tactic bench kinematics            # taxel Jacobians for (100, 8) configurations
tactic bench env                   # Maze step with and without images
tactic bench kinematics --device cuda --batch 1000 30
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> int:
    from tactic import benchmarks as b

    p = argparse.ArgumentParser(
        prog="tactic bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="what", required=True)
    k = sub.add_parser("kinematics", help="batched FK and taxel Jacobians")
    k.add_argument("--batch", type=int, nargs="+", default=[100, 8])
    k.add_argument("--device", default="cpu")
    k.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    k.add_argument("--repeats", type=int, default=50)
    e = sub.add_parser("env", help="Maze environment step")
    e.add_argument("--steps", type=int, default=100)
    e.add_argument("--image-size", type=int, default=64)
    args = p.parse_args(argv)
    if args.what == "kinematics":
        res = b.bench_kinematics(tuple(args.batch), args.device, args.dtype, args.repeats)
    else:
        res = b.bench_env(args.steps, args.image_size)
    print(json.dumps({"benchmark": args.what, "machine": b.machine(), "results": res}, indent=2))
    return 0
