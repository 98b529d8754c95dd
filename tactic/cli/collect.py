"""``tactic collect``: record an offline dataset of expert and random-play episodes.

    tactic collect --task maze --preset ci --out data/maze_ci
    tactic collect --task maze --preset small --workers 2 --out data/maze_small
    tactic collect --task maze --expert 125 --random 125 --preset paper --out data/maze
    tactic collect --preset paper --backend ray --ray-address auto --out /shared/data/maze
    tactic collect --task granular --preset ci --out data/granular_ci

Presets (``--preset``): ``ci`` 2 + 2 short episodes at 32 x 32; ``small`` 20 + 20 episodes of
up to 15 s at 64 x 64 (a CPU collects it well under an hour); ``paper`` 125 + 125 of up to
30 s. A task with presets of its own uses them under the same names (``--task granular``:
its scripted and random pushes, ``ci`` 1 + 1 episodes of 2 s, ``small`` 20 + 40 of 15 s,
``paper`` 200 + 800 of 30 s; :data:`tactic.data.presets.TASK_PRESETS`). ``--expert`` /
``--random`` override the preset's counts. Resumable: rerun the same
command and completed episodes are skipped (a crashed episode is redone); increasing the
counts extends the dataset. Ctrl-C or SIGTERM stops the workers and keeps every finished
episode (exit 130 / 143); rerun to resume. See :mod:`tactic.data.collect`.

``--backend ray`` collects every episode as one Ray task (a local Ray instance, or a cluster
with ``--ray-address``) and writes each here as it arrives; the dataset equals a local run's
(see docs/scaling.md).

The ``tactic-k`` expert driver drives with the TACTIC-K controller, which this command builds
(:func:`build_controller`) and passes to the collection: ``tactic.data`` never imports the
planners.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os

log = logging.getLogger(__name__)


def build_controller(name: str, env):
    """The registered controller ``name`` for an expert driver on ``env`` (picklable use:
    ``functools.partial(build_controller, name)``, called in each worker)."""
    from tactic.planners.controller import make_controller

    return make_controller(name, task=env.task)  # F_safe, f_min, control rate of the task


def main(argv: list[str] | None = None) -> int:
    # the rendering backend must be chosen before mujoco is imported (workers inherit it)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tactic.cli.options import add_backend_options, ray_config
    from tactic.data.drivers import DRIVERS
    from tactic.data.presets import PRESETS

    experts = sorted(n for n, e in DRIVERS.items() if e.meta.get("kind") == "expert")

    p = argparse.ArgumentParser(
        prog="tactic collect",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", default="maze")
    p.add_argument("--preset", default="small", choices=PRESETS.names())
    p.add_argument("--expert", type=int, default=None, help="expert episodes (preset's if unset)")
    p.add_argument("--random", type=int, default=None, help="random-play episodes")
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default 1); with --backend ray: the tasks a local "
                   "Ray instance runs at a time")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="base seed of all episodes")
    p.add_argument("--expert-driver", default=None, choices=experts,
                   help="expert: the planner's path tracked (track) or TACTIC-K")  # fmt: skip
    p.add_argument("--image-size", type=int, default=None, help="square image size, px")
    p.add_argument("--no-images", action="store_true", help="record low-dimensional keys only")
    p.add_argument("--expert-seconds", type=float, default=None)
    p.add_argument("--random-seconds", type=float, default=None)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_options(p)
    args = p.parse_args(argv)
    try:
        ray = ray_config(args, workers_given=args.workers is not None)
    except (ImportError, ValueError) as e:
        p.error(str(e))
    args.workers = args.workers or 1

    from tactic.data.collect import collect
    from tactic.data.presets import preset
    from tactic.data.report import format_info
    from tactic.data.storage import DatasetError, EpisodeStore
    from tactic.data.workers import Interrupted
    from tactic.envs import ENVS

    if args.task not in ENVS:
        p.error(f"unknown task {args.task!r}; known tasks: {sorted(ENVS)}")
    over = {"task": args.task, "seed": args.seed}
    for name, value in (
        ("n_expert", args.expert),
        ("n_random", args.random),
        ("expert", args.expert_driver),
        ("image_size", args.image_size),
        ("expert_seconds", args.expert_seconds),
        ("random_seconds", args.random_seconds),
    ):
        if value is not None:
            over[name] = value
    if args.no_images:
        over["images"] = False
    cfg = preset(args.preset, **over)
    wants = DRIVERS.entry(cfg.expert).meta.get("controller")
    controller = functools.partial(build_controller, wants) if wants else None
    try:
        report = collect(
            args.out, cfg, workers=args.workers, progress=not args.no_progress,
            controller=controller, ray=ray,
        )  # fmt: skip
    except DatasetError as e:
        log.error("%s", e)
        return 1
    except Interrupted as e:
        log.error("interrupted by %s; rerun the same command to resume", e)
        return 128 + e.signum
    brief = {k: v for k, v in report.items() if k != "stats"}
    log.info("collection report: %s", json.dumps(brief))
    print(format_info(EpisodeStore(args.out)))
    return 1 if report["failed"] else 0
