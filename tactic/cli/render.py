"""``tactic render``: one picture of a task, as a person sees it and as the controller does.

    tactic render --task maze --seed 0 --out maze.png
    tactic render --task all --out pictures/          # one picture per registered task
    tactic render --task maze-v0 --steps 80 --view-size 1280 720 --out maze-v0.png

The top of the picture is the scene from a third-person camera (the whole pole field and the
arm, the taxel pads coloured by force, contacts on uncovered links, the goal); below it, what
the controller sees: RGB, depth, segmentation, the proximity mask and the taxel forces. With
``--steps N`` the arm first drives toward the goal configuration for N control steps (a
plain joint-space P law), so the picture shows contact with the poles. ``--panel-only``
writes the controller's panel alone (the picture of earlier versions).
"""

from __future__ import annotations

import logging
from pathlib import Path

from tactic.cli.options import VerbParser, nonnegative_int, positive_int

log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    p = VerbParser(prog="tactic render", description=__doc__)
    p.add_argument("--task", default="maze", help="registered task name, or 'all' (default: maze)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument(
        "--out",
        default="maze.png",
        help="output image path; with --task all, a folder that gets <task>.png",
    )
    p.add_argument(
        "--size", type=positive_int, default=128, help="controller image side in px (default 128)"
    )
    p.add_argument(
        "--view-size",
        type=positive_int,
        nargs=2,
        default=[854, 480],
        metavar=("W", "H"),
        help="third-person view, px (default 854 480)",
    )
    p.add_argument(
        "--steps",
        type=nonnegative_int,
        default=40,
        help="control steps toward the goal before the snapshot (default 40)",
    )
    p.add_argument("--panel-only", action="store_true", help="the controller's panel alone")
    args = p.parse_args(argv)

    from tactic.envs import ENVS

    if args.task == "all":
        tasks, folder = sorted(ENVS), Path(args.out)
        if folder.suffix:
            p.error(f"--task all writes one picture per task: --out must be a folder, not {folder}")
        outs = [folder / f"{t}.png" for t in tasks]
    elif args.task not in ENVS:
        p.error(f"unknown task {args.task!r}; known tasks: {sorted(ENVS)} (or 'all')")
    else:
        tasks, outs = [args.task], [Path(args.out)]
    for task, out in zip(tasks, outs, strict=True):
        print(render_task(task, out, args.seed, args.size, tuple(args.view_size), args.steps,
                          args.panel_only))  # fmt: skip
    return 0


def render_task(
    task: str,
    out: Path,
    seed: int = 0,
    size: int = 128,
    view_size: tuple[int, int] = (854, 480),
    steps: int = 40,
    panel_only: bool = False,
) -> Path:
    """Write the picture of ``task`` (seeded layout, ``steps`` P-law steps) to ``out``."""
    from tactic import keys
    from tactic.envs import make
    from tactic.envs.view import ThirdPersonView, ViewConfig
    from tactic.viz import observation_panel, task_picture

    env = make(task, seed=seed, image_size=size)
    try:
        td = env.reset()
        for _ in range(steps):
            goal = td.get(keys.GOAL_Q)  # a task with subgoals moves it on
            td.set(keys.ACTION, (2.0 * (goal - td.get(keys.Q))).clamp(-1.0, 1.0))
            td = env.step(td)["next"]
        f = td.get(keys.TACTILE)
        title = (
            f"{task}, seed {seed}, step {steps}: goal distance "
            f"{td.get(keys.GOAL_DIST).item():.3f} m, max taxel force {f.max().item():.1f} N, "
            f"unsensed {td.get(keys.UNSENSED_FORCE).item():.1f} N"
        )
        kw = dict(f_safe=env.task.f_safe, title=title, groups=env.robot.layout.groups)
        if panel_only:
            return observation_panel(td, out, **kw)
        w, h = view_size
        view = ThirdPersonView(env, ViewConfig(width=w, height=h, **env.view_camera))
        try:
            image = view.render(f.cpu().numpy())
        finally:
            view.close()
        return task_picture(image, td, out, **kw)
    finally:
        env.close()
