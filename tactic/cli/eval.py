"""``tactic eval``: closed-loop evaluation of named controllers with the paper's metrics.

    tactic eval --task maze --controller tactic-k --episodes 20 --seed 0 --out runs/x
    tactic eval --controller tactic-k tactic-k-nocasa --episodes 20 --out runs/ablate
    tactic eval --suite maze-ablations --episodes 30 --workers 2 --out runs/suite  # paper's study

Writes to ``--out``: ``results.json`` (summary per controller, with steps/s), ``episodes.csv``
(one row per episode), ``episodes/<controller>/<seed>.json`` (resumable: finished episodes
are not rerun, so a stopped run continues where it was), a force / goal-distance plot of the
first episode per controller and, with ``--video``, an mp4 of it (third-person view with
the pads coloured by force, the controller's camera and proximity mask, a force /
goal-distance strip; :mod:`tactic.eval.video`) with a png of its strongest contact; suites
also write ``report.md`` (a table per paper table and the cost of the run).

Each episode record carries what produced it (task, controller, seed, episode cap,
checkpoint SHA-256s, tactic version and source hash): a rerun into the same ``--out`` with
other settings is refused with what differs, or reruns those episodes with
``--overwrite-stale`` (which also reruns unreadable records). ``--set hybrid.w_goal=5``
changes a planner setting (:mod:`tactic.planners.overrides`; recorded in the provenance, so
a sweep writes each value to its own ``--out``). Every file is written
atomically. ``--workers N`` runs episodes in N spawned processes (each with ``--threads``
torch threads); results equal a serial run's. ``--backend ray`` runs every episode as one
Ray task instead (a local Ray instance, or a cluster with ``--ray-address``; ``--ray-cpus`` /
``--ray-gpus`` per episode) and writes the same files here as each finishes (see
docs/scaling.md). Ctrl-C (SIGINT) or SIGTERM cancels the queued episodes, stops the workers
(or cancels the Ray tasks) and writes the summary of the finished ones. Prints a markdown
table.
"""

from __future__ import annotations

import logging
import signal
from pathlib import Path

from tactic.cli.options import (
    VerbParser,
    add_backend_options,
    add_checkpoint_options,
    checkpoint_dir,
    checkpoint_kwargs,
    nonnegative_int,
    positive_int,
    ray_config,
)

log = logging.getLogger(__name__)


def _parser(controllers: list[str], suites: list[str]) -> VerbParser:
    p = VerbParser(prog="tactic eval", description=__doc__)
    p.add_argument("--task", default="maze", help="registered task (default: maze)")
    p.add_argument(
        "--controller", nargs="+", default=["tactic-k"], help=f"one or more of {controllers}"
    )
    p.add_argument(
        "--suite",
        choices=suites,
        default=None,
        help="run every variant of a study (overrides --controller) and write report.md "
        "with one table per paper table",
    )
    p.add_argument("--episodes", type=positive_int, default=None, help="episodes (default 20)")
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=None,
        help="first seed (default 0); episodes use seed..seed+n-1",
    )
    p.add_argument(
        "--seeds",
        type=nonnegative_int,
        nargs="+",
        default=None,
        metavar="S",
        help="these seeds instead of --seed/--episodes (e.g. rerun the seeds two controllers "
        "disagree on); each once, in the order given",
    )
    p.add_argument("--out", default="runs/eval", help="run folder (created; resumable)")
    p.add_argument(
        "--max-steps", type=positive_int, default=None, help="episode length (default: task's)"
    )
    p.add_argument(
        "--skin",
        default=None,
        help="skin layout of the task's robot (e.g. kinova-22 for the hardware layout; "
        "default: the task's)",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="record the first episode of each controller as mp4 (third-person view with the "
        "pads coloured by force, the controller's camera and mask, a force / goal-distance "
        "strip) and its strongest-contact frame as png",
    )
    p.add_argument(
        "--video-size",
        type=positive_int,
        nargs=2,
        default=[854, 480],
        metavar=("W", "H"),
        help="third-person view of the video, px (default 854 480)",
    )
    p.add_argument(
        "--rerun",
        default=None,
        metavar="OUT.rrd",
        help="also log the first episode of each controller to this rerun recording (links, "
        "taxel forces, contact normals, actions, RGB-D and mask, planned paths; needs "
        "pip install 'tactic[viz]')",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="change a planner setting, e.g. --set hybrid.w_goal=5 --set mppi.n_particles=200 "
        "(sections: mppi, cost, hybrid; nested by dots: mppi.shaping.sigma_null); each "
        "controller gets the sections it takes; recorded in every episode's provenance",
    )
    p.add_argument("--threads", type=positive_int, default=None, help="torch threads (per worker)")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="episode worker processes (spawned; each with --threads torch threads, default "
        "1); with --backend ray: the tasks a local Ray instance runs at a time",
    )
    p.add_argument(
        "--overwrite-stale",
        action="store_true",
        help="rerun finished episodes whose record was produced with other settings or is "
        "unreadable (default: refuse, saying what differs)",
    )
    add_checkpoint_options(p)
    add_backend_options(p)
    return p


def main(argv: list[str] | None = None) -> int:
    from tactic.envs import ENVS
    from tactic.eval.suites import SUITES, Run, suite_runs
    from tactic.planners.controller import CONTROLLERS

    p = _parser(sorted(CONTROLLERS), sorted(SUITES))
    args = p.parse_args(argv)
    if args.task not in ENVS:
        p.error(f"unknown task {args.task!r}; known tasks: {sorted(ENVS)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {out} is a file, not a folder")
    if args.seeds and (args.seed is not None or args.episodes is not None):
        p.error("--seeds names the episodes itself: give it without --seed and --episodes")
    args.seed = 0 if args.seed is None else args.seed
    args.episodes = 20 if args.episodes is None else args.episodes
    if args.suite:
        runs = suite_runs(args.suite, base_task=args.task)
    else:
        runs = [Run(n, args.task, n) for n in dict.fromkeys(args.controller)]
    for r in runs:
        if r.task not in ENVS:
            p.error(f"unknown task {r.task!r}; known tasks: {sorted(ENVS)}")
        if r.controller not in CONTROLLERS:
            p.error(f"unknown controller {r.controller!r}; known: {sorted(CONTROLLERS)}")
    try:
        ckpts = checkpoint_kwargs(args)
    except (OSError, ValueError) as e:
        p.error(str(e))
    _check_used(p, ckpts, [r.controller for r in runs])
    args.overrides = _overrides(p, args.set, [r.controller for r in runs])
    try:
        args.ray = ray_config(args, workers_given=args.workers is not None)
    except (ImportError, ValueError) as e:
        p.error(str(e))
    args.workers = args.workers or 1
    if args.ray is not None:  # a Ray worker may run in another folder (or on another node)
        ckpts = {k: str(Path(v).resolve()) for k, v in ckpts.items()}
    with checkpoint_dir(args.checkpoints):
        return _run(p, args, argv, runs, ckpts)


def _overrides(p: VerbParser, items: list[str], controllers: list[str]) -> tuple:
    """``--set`` items parsed; a section that no selected controller takes is an error."""
    from tactic.planners.overrides import applicable, parse_overrides

    try:
        overrides = parse_overrides(items)
    except ValueError as e:
        p.error(str(e))
    used = {k for c in dict.fromkeys(controllers) for k, _ in applicable(c, overrides)}
    unused = [k for k, _ in overrides if k not in used]
    if unused:
        names = ", ".join(dict.fromkeys(controllers))
        p.error(f"--set {', '.join(unused)} given, but no selected controller ({names}) takes it")
    return overrides


def _check_used(p: VerbParser, ckpts: dict, controllers: list[str]) -> None:
    """A checkpoint option that no selected controller takes is an error (not ignored)."""
    from tactic.cli.options import CHECKPOINT_OPTIONS
    from tactic.eval.experiment import unused_checkpoints

    unused = [CHECKPOINT_OPTIONS[k][0] for k in unused_checkpoints(controllers, ckpts)]
    if unused:
        names = ", ".join(dict.fromkeys(controllers))
        p.error(f"{', '.join(unused)} given, but no selected controller ({names}) takes it")


def _run(p: VerbParser, args, argv, runs, ckpts: dict) -> int:
    import torch
    from rich.progress import Progress

    from tactic.eval.experiment import (
        StaleResults,
        finished_rows,
        pending_jobs,
        prepare_jobs,
        write_summary,
    )
    from tactic.eval.pool import Interrupted, stop_on_signals
    from tactic.eval.report import markdown_table, person_table
    from tactic.eval.runner import run_jobs

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    seeds = (
        list(dict.fromkeys(args.seeds))
        if args.seeds
        else list(range(args.seed, args.seed + args.episodes))
    )
    command = "tactic eval " + " ".join(argv if argv is not None else [])
    interrupted = None
    with stop_on_signals():
        try:
            env_options = {"skin_layout": args.skin} if args.skin else {}
            prepared = prepare_jobs(runs, out, seeds, args.max_steps, ckpts, args.video,
                                    skip_missing=bool(args.suite), env_options=env_options,
                                    video_size=tuple(args.video_size),
                                    overrides=args.overrides)  # fmt: skip
            jobs, missing = prepared.jobs, prepared.missing
            todo = pending_jobs(jobs, args.overwrite_stale)
        except (FileNotFoundError, StaleResults, ValueError) as e:  # ValueError: a model
            p.error(str(e))  # made for another task (skin), an option out of range
        except KeyError as e:  # e.g. an unknown --skin: the registry lists the known ones
            p.error(str(e.args[0]) if e.args else str(e))
        except Interrupted as e:  # before any episode ran: nothing to summarise
            log.warning("%s while preparing the run; nothing was run", e)
            return e.exit_code
        out.mkdir(parents=True, exist_ok=True)
        log.info(
            "%d episodes, %d already done, %s",
            len(jobs),
            len(jobs) - len(todo),
            f"{args.workers} workers" if args.ray is None else "one Ray task each",
        )
        try:
            with Progress() as progress:
                bars = {}
                for r in runs:
                    if r.label in missing:
                        continue
                    n_todo = sum(1 for j in todo if j.label == r.label)
                    bars[r.label] = progress.add_task(
                        r.label, total=len(seeds), completed=len(seeds) - n_todo
                    )
                run_jobs(
                    todo,
                    workers=args.workers,
                    threads=args.threads or 1,
                    on_done=lambda job, row: progress.advance(bars[job.label]),
                    ray=args.ray,
                )
        except Interrupted as e:
            interrupted = e
            log.warning("%s: queued episodes cancelled; summarising the finished ones", e)
    rows = finished_rows(runs, jobs, missing)
    name = None if interrupted is None else signal.Signals(interrupted.signum).name
    summary = write_summary(out, rows, args.task, seeds, command, interrupted=name)
    if interrupted is None and args.rerun:
        _rerun_episodes(runs, missing, seeds, Path(args.rerun), args.max_steps, ckpts,
                        args.overrides)  # fmt: skip
    print(markdown_table(summary))
    if person_table(summary):  # a task with a person: the wipe and the forces on them
        print("\n" + person_table(summary))
    if args.suite:
        from tactic.eval.files import write_text_atomic
        from tactic.eval.suites import suite_report

        report = suite_report(args.suite, summary, missing, argv, base_task=args.task, rows=rows)
        write_text_atomic(out / "report.md", report)
        print(f"\nsuite report: {out / 'report.md'}")
    return 0 if interrupted is None else interrupted.exit_code


def _rerun_episodes(runs, missing, seeds, path: Path, max_steps, ckpts, overrides=()) -> None:
    """The first seed of each run again, in this process, logged to ``path`` (rerun).

    Episodes are seeded and controllers reset, so this is the evaluated episode; the env
    renders images for the recording even when the controller runs blind.
    """
    from tactic.envs import make
    from tactic.eval.experiment import controller_checkpoints
    from tactic.eval.rerun_log import RerunLogger
    from tactic.eval.runner import run_episode
    from tactic.planners.controller import make_controller
    from tactic.planners.overrides import applicable, merged, override_options

    env_kwargs = {"max_steps": max_steps} if max_steps else {}
    logger = None
    try:
        for r in runs:
            if r.label in missing:
                continue
            env = make(r.task, seed=seeds[0], images=True, **env_kwargs)
            task = env.task
            if logger is None:
                logger = RerunLogger(path, env.robot, task.f_safe, task.f_min, task.control_dt)
            options = override_options(applicable(r.controller, merged(task.planner, overrides)))
            ckpt = controller_checkpoints(r.controller, ckpts)
            ctrl = make_controller(r.controller, task=task, **ckpt, **options)
            run_episode(env, ctrl, seeds[0], on_step=logger.episode(r.label))
            env.close()
    finally:
        if logger is not None:
            logger.close()
            log.info("wrote %s (open it with: rerun %s)", path, path)
