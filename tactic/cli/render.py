"""``tactic render``: one picture panel of what the controller sees.

    tactic render --task maze --seed 0 --out maze.png

The panel holds RGB, depth, segmentation, the proximity mask and the taxel forces. With
``--steps N`` the arm first drives toward the goal configuration for N control steps (a
plain joint-space P law), so the panel shows contact with the poles.
"""

from __future__ import annotations

import logging

from tactic.cli.options import VerbParser, nonnegative_int, positive_int

log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    p = VerbParser(prog="tactic render", description=__doc__)
    p.add_argument("--task", default="maze", help="registered task name (default: maze)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--out", default="maze.png", help="output image path")
    p.add_argument("--size", type=positive_int, default=128, help="image side in px (default 128)")
    p.add_argument(
        "--steps",
        type=nonnegative_int,
        default=40,
        help="control steps toward the goal before the snapshot (default 40)",
    )
    args = p.parse_args(argv)

    from tactic import keys
    from tactic.envs import ENVS, make
    from tactic.viz import observation_panel

    if args.task not in ENVS:
        p.error(f"unknown task {args.task!r}; known tasks: {sorted(ENVS)}")
    env = make(args.task, seed=args.seed, image_size=args.size)
    td = env.reset()
    goal = td.get(keys.GOAL_Q)
    for _ in range(args.steps):
        td.set(keys.ACTION, (2.0 * (goal - td.get(keys.Q))).clamp(-1.0, 1.0))
        td = env.step(td)["next"]
    f = td.get(keys.TACTILE)
    title = (
        f"{args.task}, seed {args.seed}, step {args.steps}: goal distance "
        f"{td.get(keys.GOAL_DIST).item():.3f} m, max taxel force {f.max().item():.1f} N, "
        f"unsensed {td.get(keys.UNSENSED_FORCE).item():.1f} N"
    )
    out = observation_panel(
        td, args.out, f_safe=env.task.f_safe, title=title, groups=env.robot.layout.groups
    )
    env.close()
    print(out)
    return 0
