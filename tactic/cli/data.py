"""``tactic data``: inspect and maintain offline datasets.

tactic data info data/maze_small                 summary: episodes, stats, k_spr, forces
tactic data info data/maze_small --plot info.png  ... and a plot of it
tactic data info data/maze_small --verify         ... after checking every file's sha256
tactic data stats data/maze_small                 recompute stats.json
tactic data plan-stats --seeds 100 --out runs/rrt_free_vs_contact.json
                                                  RRT free vs contact-permitting paths
tactic data coverage data/maze_small --states 200 --plot cov.png
                                                  dataset actions and contacts against
                                                  TACTIC-K's candidate batches (JSON)
tactic data export --format lerobot out/maze_lerobot data/maze_small
                                                  the dataset in the LeRobotDataset v3.0
                                                  layout (parquet + mp4; docs/interop.md)
tactic data import --format lerobot out/maze_lerobot data/maze_back
                                                  such an export back into our layout
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tactic data",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    info = sub.add_parser("info", help="print a dataset summary")
    info.add_argument("path")
    info.add_argument("--plot", default=None, help="write a PNG summary plot here")
    info.add_argument("--verify", action="store_true", help="check every file's sha256")
    info.add_argument("--json", action="store_true", help="print stats.json instead of text")
    st = sub.add_parser("stats", help="recompute normalisation statistics and the k_spr fit")
    st.add_argument("path")
    ps = sub.add_parser("plan-stats", help="RRT-Connect: collision-free vs contact-permitting")
    ps.add_argument("--task", default="maze")
    ps.add_argument("--seeds", type=int, default=100)
    ps.add_argument("--first-seed", type=int, default=0)
    ps.add_argument("--max-iters", type=int, default=None, help="planner budget (iterations)")
    ps.add_argument("--out", default=None, help="write the full result (per seed) as JSON")
    cv = sub.add_parser(
        "coverage", help="dataset actions and contacts against the planner's candidates"
    )
    cv.add_argument("path")
    cv.add_argument("--controller", default="tactic-k", help="registered controller")
    cv.add_argument("--states", type=int, default=200, help="planning states sampled")
    cv.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3],
                    help="layout seeds of the closed-loop episodes")  # fmt: skip
    cv.add_argument("--every", type=int, default=4, help="control steps between states")
    cv.add_argument("--task", default=None, help="task to plan on (default: the dataset's)")
    cv.add_argument("--f-min", type=float, default=None, help="N (default: the dataset's)")
    cv.add_argument("--f-safe", type=float, default=None, help="N (default: the dataset's)")
    cv.add_argument("--plot", default=None, help="write per-joint histograms (PNG) here")
    cv.add_argument("--out", default=None, help="also write the JSON here")
    ex = sub.add_parser("export", help="write the dataset in another format (LeRobot v3.0)")
    ex.add_argument("--format", choices=["lerobot"], default="lerobot")
    ex.add_argument("out", help="new directory of the exported dataset")
    ex.add_argument("path", help="our dataset")
    ex.add_argument("--episodes-per-file", type=int, default=100,
                    help="episodes per data parquet / mp4 file")  # fmt: skip
    ex.add_argument("--crf", type=int, default=18, help="H.264 quality of the RGB video (0-51)")
    im = sub.add_parser("import", help="read an export back into our layout")
    im.add_argument("--format", choices=["lerobot"], default="lerobot")
    im.add_argument("src", help="a LeRobot v3.0 dataset written by `tactic data export`")
    im.add_argument("path", help="new directory of our dataset")
    return p


def _export(args) -> None:
    from rich.progress import Progress

    from tactic.data.lerobot import export_lerobot

    with Progress() as bar:
        task = bar.add_task("export", total=None)
        res = export_lerobot(
            args.path, args.out, episodes_per_file=args.episodes_per_file, crf=args.crf,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )  # fmt: skip
    log.info("wrote %d episodes, %d frames, %d files to %s", res.episodes, res.frames,
             len(res.files), res.root)  # fmt: skip


def _coverage(args) -> dict:
    import numpy as np

    from tactic.cli.collect import build_controller
    from tactic.data.coverage import (
        coverage_report,
        dataset_actions,
        planner_candidates,
        plot_coverage,
    )
    from tactic.data.storage import EpisodeStore
    from tactic.envs import ENVS, make

    store = EpisodeStore(args.path)
    task = args.task or store.meta["task"]
    if task not in ENVS:
        raise SystemExit(f"unknown task {task!r} (dataset {args.path}); known: {sorted(ENVS)}")
    env = make(task, seed=0, images=False)
    try:
        ctrl = build_controller(args.controller, env)
        cand, force, used = planner_candidates(
            env, ctrl, args.states, seeds=tuple(args.seeds), every=args.every
        )
    finally:
        env.close()
    rep = coverage_report(store, cand, force, f_min=args.f_min, f_safe=args.f_safe)
    rep["planner"] = {"controller": args.controller, "task": task, "seeds": used,
                      "every": args.every}  # fmt: skip
    if args.plot:
        qd = rep.get("qd_max")
        title = f"{args.path}: dataset vs {args.controller} candidates ({len(cand)} states)"
        path = plot_coverage(dataset_actions(store), cand, args.plot,
                             None if qd is None else np.asarray(qd), title)  # fmt: skip
        log.info("wrote %s", path)
    return rep


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tactic.data.storage import DatasetError, EpisodeStore

    try:
        if args.cmd == "info":
            from tactic.data.report import format_info, plot_info

            store = EpisodeStore(args.path, deep=args.verify)
            if args.verify:
                log.info("all %d episodes match their sha256", len(store))
            print(json.dumps(store.stats, indent=1) if args.json else format_info(store))
            if args.plot:
                log.info("wrote %s", plot_info(store, args.plot))
        elif args.cmd == "stats":
            from tactic.data.report import format_info
            from tactic.data.stats import write_stats

            write_stats(args.path)
            print(format_info(EpisodeStore(args.path)))
        elif args.cmd == "plan-stats":
            import dataclasses

            from tactic.data.rrt import RRTConfig, free_vs_contact

            cfg = RRTConfig()
            if args.max_iters:
                cfg = dataclasses.replace(cfg, max_iters=args.max_iters)
            res = free_vs_contact(args.seeds, args.first_seed, cfg, task=args.task)
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                Path(args.out).write_text(json.dumps(res, indent=1))
            brief = {k: v for k, v in res.items() if k not in ("per_seed", "config")}
            print(json.dumps(brief, indent=1))
        elif args.cmd == "export":
            _export(args)
        elif args.cmd == "import":
            from tactic.data.lerobot import import_lerobot
            from tactic.data.report import format_info

            import_lerobot(args.src, args.path)
            print(format_info(EpisodeStore(args.path)))
        elif args.cmd == "coverage":
            rep = _coverage(args)
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                Path(args.out).write_text(json.dumps(rep, indent=1))
            print(json.dumps(rep, indent=1))
    except DatasetError as e:
        log.error("%s", e)
        return 1
    return 0
