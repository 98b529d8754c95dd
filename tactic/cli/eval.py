"""``tactic eval``: closed-loop evaluation of named controllers with the paper's metrics.

    tactic eval --task maze --controller tactic-k --episodes 20 --seed 0 --out runs/x
    tactic eval --controller tactic-k tactic-k-nocasa --episodes 20 --out runs/ablate
    tactic eval --suite maze-ablations --episodes 30 --workers 2 --out runs/suite  # paper's study

Writes to ``--out``: ``results.json`` (summary per controller, with steps/s), ``episodes.csv``
(one row per episode), ``episodes/<controller>/<seed>.json`` (resumable: finished episodes
are not rerun, so a stopped run continues where it was), a force / goal-distance plot of the
first episode per controller and, with ``--video``, an mp4 of it with the taxel-force
overlay; suites also write ``report.md`` (a table per paper table and the cost of the run).
``--workers N`` runs episodes in N spawned processes (each with ``--threads`` torch
threads); results equal a serial run's. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    from tactic.planners.controller import CONTROLLERS

    p = argparse.ArgumentParser(
        prog="tactic eval",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--task", default="maze")
    p.add_argument(
        "--controller",
        nargs="+",
        default=["tactic-k"],
        help=f"one or more of {sorted(CONTROLLERS)}",
    )
    p.add_argument(
        "--suite",
        choices=sorted(SUITES),
        default=None,
        help="run every variant of a study (overrides --controller) and write report.md "
        "with one table per paper table",
    )
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="first seed; episodes use seed..seed+n-1")
    p.add_argument("--out", default="runs/eval")
    p.add_argument("--max-steps", type=int, default=None, help="episode length (default: task's)")
    p.add_argument("--video", action="store_true", help="record the first episode as mp4")
    p.add_argument("--threads", type=int, default=None, help="torch threads (per worker)")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="episode worker processes (spawned; each with --threads torch threads, default 1)",
    )
    p.add_argument("--world-model", default=None, help="world-model checkpoint (learned variants)")
    p.add_argument("--draft", default=None, help="draft-model checkpoint (two-fidelity)")
    p.add_argument("--value", default=None, help="IQL value checkpoint")
    args = p.parse_args(argv)

    import torch
    from rich.progress import Progress

    from tactic.envs import make
    from tactic.eval.metrics import summarize
    from tactic.eval.report import markdown_table, write_csv, write_json, write_video
    from tactic.eval.runner import EpisodeJob, run_episode, run_jobs
    from tactic.planners.controller import make_controller

    if args.threads:
        torch.set_num_threads(args.threads)
    # (label, task, controller): the base task's rows are labelled by the controller name,
    # other tasks' (a suite's dynamic Maze) by "<controller>@<task>"
    if args.suite:
        runs = []
        for _, task, names in SUITES[args.suite]:
            task = task or args.task
            for n in names:
                label = n if task == args.task else f"{n}@{task}"
                runs.append((label, task, n))
        runs = list(dict.fromkeys(runs))
    else:
        runs = [(n, args.task, n) for n in dict.fromkeys(args.controller)]
    for _, _, name in runs:
        if name not in CONTROLLERS:
            p.error(f"unknown controller {name!r}; known: {sorted(CONTROLLERS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = (("max_steps", args.max_steps),) if args.max_steps else ()
    ckpts = tuple(
        (k, v)
        for k, v in (
            ("world_model", args.world_model),
            ("draft", args.draft),
            ("value", args.value),
        )
        if v is not None
    )
    seeds = list(range(args.seed, args.seed + args.episodes))
    missing, jobs, ctrls = {}, [], {}
    for label, task, name in runs:
        try:  # fail fast on a missing checkpoint, before any worker starts
            ctrls[name] = ctrls.get(name) or make_controller(name, **dict(ckpts))
        except FileNotFoundError as e:
            if not args.suite:
                raise
            log.error("%s skipped: %s", label, e)
            missing[label] = str(e)
            continue
        images = CONTROLLERS[name].uses_images
        for i, seed in enumerate(seeds):
            jobs.append(
                EpisodeJob(
                    task,
                    name,
                    seed,
                    str(out),
                    label,
                    env_kwargs,
                    ckpts,
                    plot=i == 0,
                    video=args.video and i == 0 and images,
                )
            )
    todo = [j for j in jobs if j.done() is None]
    log.info(
        "%d episodes, %d already done, %d workers", len(jobs), len(jobs) - len(todo), args.workers
    )
    with Progress() as progress:
        bars = {}
        for label, _, _ in runs:
            if label in missing:
                continue
            n_done = sum(1 for j in jobs if j.label == label) - sum(
                1 for j in todo if j.label == label
            )
            bars[label] = progress.add_task(label, total=len(seeds), completed=n_done)
        run_jobs(
            todo,
            workers=args.workers,
            threads=args.threads or 1,
            on_done=lambda job, row: progress.advance(bars[job.label]),
        )
    summary, all_rows = {}, []
    for label, task, name in runs:
        if label in missing:
            continue
        rows = [j.done() for j in jobs if j.label == label]
        summary[label] = summarize(rows)
        all_rows += rows
        if args.video and not CONTROLLERS[name].uses_images:
            # controllers without images run blind; their video is one extra rendered episode
            venv = make(task, seed=seeds[0], images=True, image_size=128, **dict(env_kwargs))
            tr = run_episode(venv, ctrls[name], seeds[0], record_frames=True)
            write_video(
                tr.frames,
                tr.arrays()["forces"],
                venv.cfg.f_safe,
                out / f"{label}_seed{seeds[0]}.mp4",
            )
            venv.close()
    write_csv(out / "episodes.csv", all_rows)
    write_json(
        out / "results.json",
        {
            "task": args.task,
            "seeds": seeds,
            "controllers": summary,
            "command": "tactic eval " + " ".join(argv if argv is not None else []),
        },
    )
    print(markdown_table(summary))
    if args.suite:
        report = suite_report(args.suite, summary, missing, argv, base_task=args.task)
        (out / "report.md").write_text(report)
        print(f"\nsuite report: {out / 'report.md'}")
    return 0


# paper tables of the simulation study -> the controllers compared in each
# (title, task or None for --task, controllers)
SUITES = {
    "maze-ablations": [
        (
            "Contact-centric representation (paper: NoTacNoMask / NoTac / TACTIC)",
            None,
            ["tactic-notacnomask", "tactic-notac", "tactic"],
        ),
        ("Contact-aware sampling (paper: NoCaSa / TACTIC)", None, ["tactic-nocasa", "tactic"]),
        (
            "Latent / kinematic / hybrid rollouts (paper: TACTIC-L / TACTIC-K / TACTIC)",
            None,
            ["tactic-l", "tactic-k", "tactic"],
        ),
        (
            "Safety QP (paper: contact-aware vs contact-aware + QP)",
            None,
            ["tactic-noqp", "tactic"],
        ),
        (
            "Terminal value (paper: without / with the value function)",
            None,
            ["tactic-novalue", "tactic"],
        ),
        ("Dynamic Maze (moving poles): TACTIC-K / TACTIC", "maze-dynamic", ["tactic-k", "tactic"]),
    ],
}


def suite_report(suite: str, summary: dict, missing: dict, argv, base_task: str = "maze") -> str:
    from tactic.eval.report import markdown_table

    lines = [f"# {suite}", "", "Command: `tactic eval " + " ".join(argv or []) + "`", ""]
    for title, task, names in SUITES[suite]:
        lines += [f"## {title}", ""]
        labels = [n if (task or base_task) == base_task else f"{n}@{task}" for n in names]
        have = {n: summary[n] for n in labels if n in summary}
        if have:
            lines += [markdown_table(have), ""]
        for n in labels:
            if n in missing:
                lines += [f"- **{n} not run**: {missing[n]}"]
        lines.append("")
    lines += [
        "## Cost of the run",
        "",
        "Control steps per wall-clock second of one worker (planning, simulation and, for "
        "image-based variants, rendering), and the summed episode time.",
        "",
        "| controller | steps/s | episode time (min) |",
        "|---|---|---|",
    ]
    for n, s in summary.items():
        if "steps_per_s" in s:
            lines.append(f"| {n} | {s['steps_per_s']:.1f} | {s['wall_s'] / 60:.1f} |")
    return "\n".join(lines) + "\n"
