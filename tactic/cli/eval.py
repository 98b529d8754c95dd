"""``tactic eval``: closed-loop evaluation of named controllers with the paper's metrics.

    tactic eval --task maze --controller tactic-k --episodes 20 --seed 0 --out runs/x
    tactic eval --controller tactic-k tactic-k-nocasa --episodes 20 --out runs/ablate
    tactic eval --suite maze-ablations --episodes 30 --out runs/suite   # paper's study

Writes to ``--out``: ``results.json`` (summary per controller), ``episodes.csv`` (one row
per episode), ``episodes/<controller>/<seed>.json`` (resumable: finished episodes are not
rerun), a force / goal-distance plot of the first episode per controller and, with
``--video``, an mp4 of it with the taxel-force overlay. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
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
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--world-model", default=None, help="world-model checkpoint (learned variants)")
    p.add_argument("--draft", default=None, help="draft-model checkpoint (two-fidelity)")
    p.add_argument("--value", default=None, help="IQL value checkpoint")
    args = p.parse_args(argv)

    import torch
    from rich.progress import Progress

    from tactic.envs import make
    from tactic.eval.metrics import summarize
    from tactic.eval.report import markdown_table, plot_episode, write_csv, write_json, write_video
    from tactic.eval.runner import episode_record, run_episode, save_trace
    from tactic.planners.controller import make_controller

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.suite:
        args.controller = list(dict.fromkeys(n for _, names in SUITES[args.suite] for n in names))
    for name in args.controller:
        if name not in CONTROLLERS:
            p.error(f"unknown controller {name!r}; known: {sorted(CONTROLLERS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = {"max_steps": args.max_steps} if args.max_steps else {}
    seeds = list(range(args.seed, args.seed + args.episodes))
    summary, all_rows, missing = {}, [], {}
    with Progress() as progress:
        for name in args.controller:
            spec = CONTROLLERS[name]
            ep_dir = out / "episodes" / name
            ep_dir.mkdir(parents=True, exist_ok=True)
            try:
                ctrl = make_controller(
                    name, world_model=args.world_model, draft=args.draft, value=args.value
                )
            except FileNotFoundError as e:
                if not args.suite:
                    raise
                log.error("%s skipped: %s", name, e)
                missing[name] = str(e)
                continue
            env = make(args.task, seed=args.seed, images=spec.uses_images, **overrides)
            task = progress.add_task(f"{name}", total=len(seeds))
            rows = []
            for i, seed in enumerate(seeds):
                done = ep_dir / f"{seed}.json"
                if done.exists():
                    rows.append(json.loads(done.read_text()))
                    progress.advance(task)
                    continue
                # image-based controllers record the first episode's frames as they run
                record = args.video and i == 0 and spec.uses_images
                tr = run_episode(env, ctrl, seed, record_frames=record)
                if record and tr.frames:
                    write_video(
                        tr.frames,
                        tr.arrays()["forces"],
                        env.cfg.f_safe,
                        out / f"{name}_seed{seed}.mp4",
                    )
                row = {"controller": name, **episode_record(tr, env.cfg.control_dt, env.cfg.f_safe)}
                write_json(done, row)
                save_trace(tr, ep_dir / f"{seed}.npz")
                if i == 0:
                    plot_episode(
                        tr.arrays(),
                        env.cfg.control_dt,
                        env.cfg.f_safe,
                        out / f"{name}_seed{seed}_forces.png",
                        title=f"{name}, {args.task} seed {seed}",
                    )
                rows.append(row)
                progress.advance(task)
            env.close()
            if args.video and not spec.uses_images:
                venv = make(args.task, seed=seeds[0], images=True, image_size=128, **overrides)
                tr = run_episode(venv, ctrl, seeds[0], record_frames=True)
                write_video(
                    tr.frames,
                    tr.arrays()["forces"],
                    venv.cfg.f_safe,
                    out / f"{name}_seed{seeds[0]}.mp4",
                )
                venv.close()
            summary[name] = summarize(rows)
            all_rows += rows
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
        report = suite_report(args.suite, summary, missing, argv)
        (out / "report.md").write_text(report)
        print(f"\nsuite report: {out / 'report.md'}")
    return 0


# paper tables of the simulation study -> the controllers compared in each
SUITES = {
    "maze-ablations": [
        (
            "Contact-centric representation (paper: NoTacNoMask / NoTac / TACTIC)",
            ["tactic-notacnomask", "tactic-notac", "tactic"],
        ),
        ("Contact-aware sampling (paper: NoCaSa / TACTIC)", ["tactic-nocasa", "tactic"]),
        (
            "Latent / kinematic / hybrid rollouts (paper: TACTIC-L / TACTIC-K / TACTIC)",
            ["tactic-l", "tactic-k", "tactic"],
        ),
        ("Safety QP (paper: contact-aware vs contact-aware + QP)", ["tactic-noqp", "tactic"]),
        ("Terminal value (paper: without / with the value function)", ["tactic-novalue", "tactic"]),
    ],
}


def suite_report(suite: str, summary: dict, missing: dict, argv) -> str:
    from tactic.eval.report import markdown_table

    lines = [f"# {suite}", "", "Command: `tactic eval " + " ".join(argv or []) + "`", ""]
    for title, names in SUITES[suite]:
        lines += [f"## {title}", ""]
        have = {n: summary[n] for n in names if n in summary}
        if have:
            lines += [markdown_table(have), ""]
        for n in names:
            if n in missing:
                lines += [f"- **{n} not run**: {missing[n]}"]
        lines.append("")
    return "\n".join(lines)
