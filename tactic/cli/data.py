"""``tactic data``: inspect and maintain offline datasets.

tactic data info data/maze_small                 summary: episodes, stats, k_spr, forces
tactic data info data/maze_small --plot info.png  ... and a plot of it
tactic data info data/maze_small --verify         ... after checking every file's sha256
tactic data stats data/maze_small                 recompute stats.json
tactic data plan-stats --seeds 100 --out runs/rrt_free_vs_contact.json
                                                  RRT free vs contact-permitting paths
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
    return p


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
    except DatasetError as e:
        log.error("%s", e)
        return 1
    return 0
