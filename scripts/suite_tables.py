"""Markdown tables of a ``tactic eval --suite maze-ablations`` run beside the paper's numbers.

    python scripts/suite_tables.py runs/suite30            # prints markdown
    python scripts/suite_tables.py runs/suite30 --out docs/suite_tables.md --figure x.png
    python scripts/suite_tables.py runs/suite30 --seeds 0 29      # the suite's own seeds
    python scripts/suite_tables.py runs/suite30 --only tactic tactic-k   # some variants
    python scripts/suite_tables.py results/maze_v2/* results/maze_v1/tactic-k  # one run a variant

Reads the per-episode JSON files (so it also summarises a run still in progress) and
prints, per paper table, our mean +- std (SR with a bootstrap 95% interval, FV with a
bootstrap 95% interval of the mean) next to the values the paper reports, plus the cost of
the run (control steps per second per worker). Missing episodes are counted and named.
Several run folders may be given (e.g. one per variant); a variant found in two of them is an
error, so no episode is counted twice.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tactic.eval.metrics import paired_line, summarize


def suite_tables(suite: str = "maze-ablations", base_task: str = "maze"):
    """(table, its row labels) of a registered suite: the paper's numbers travel with the
    suite's tables (:mod:`tactic.eval.suites`)."""
    from tactic.eval.suites import SUITES, run_label, table_task

    out = []
    for t in SUITES.make(suite):
        task = table_task(t, base_task)
        out.append((t, [run_label(c, task, base_task) for c in t.controllers]))
    return out


def load_rows(
    run: Path | list[Path],
    seeds: tuple[int, int] | None = None,
    only: list[str] | None = None,
    base_task: str = "maze",
) -> dict[str, list[dict]]:
    """Episode rows per variant label from one or more run folders; ``seeds`` (first, last)
    and ``only`` filter them. A variant's label is its episode folder's name, with
    ``@<task>`` added when its records are of another task than ``base_task`` (a run of
    ``tactic-k`` on ``maze-dynamic`` is ``tactic-k@maze-dynamic``, as in the suite's tables)."""
    rows: dict[str, list[dict]] = {}
    where: dict[str, Path] = {}
    folders = [run] if isinstance(run, Path) else list(run)
    if len({f.resolve() for f in folders}) < len(folders):
        raise ValueError(f"a run folder is named twice in {[str(f) for f in folders]}")
    for folder in folders:
        for f in sorted((folder / "episodes").glob("*/*.json")):
            r = json.loads(f.read_text())
            name = f.parent.name
            task = r.get("task", base_task)
            if task != base_task and "@" not in name:
                name = f"{name}@{task}"
            if only is not None and name not in only:
                continue
            if where.setdefault(name, folder) != folder:
                raise ValueError(f"variant {name} is in both {where[name]} and {folder}")
            if seeds is None or seeds[0] <= r["seed"] <= seeds[1]:
                rows.setdefault(name, []).append(r)
    # in seed order, as `tactic eval` summarises them (the bootstrap intervals depend on the
    # order: file-name order, 10 before 2, gave other intervals than results.json's)
    return {k: sorted(v, key=lambda r: r["seed"]) for k, v in rows.items()}


def _fmt(m: float, s: float, nd: int = 1) -> str:
    return "-" if m != m else f"{m:.{nd}f} ± {s:.{nd}f}"


def tables(
    run: Path | list[Path],
    episodes: int | None = None,
    seeds: tuple[int, int] | None = None,
    only: list[str] | None = None,
    suite: str = "maze-ablations",
    base_task: str = "maze",
) -> str:
    rows = load_rows(run, seeds, only, base_task)
    summary = {k: summarize(v) for k, v in rows.items()}
    out = []
    for table, labels in suite_tables(suite, base_task):
        named = zip(labels, table.controllers, strict=True)
        paper = {lab: table.paper.get(c, {}) for lab, c in named}
        if only is not None:
            paper = {k: v for k, v in paper.items() if k in only}
            if len(paper) < 2:
                continue
        note = f" ({table.paper_note})" if table.paper_note else ""
        out += [f"### {table.title}{note}", ""]
        out += [
            "| variant | episodes | SR % [95% CI] | TTC (s) | FV (steps) [95% CI of mean] "
            "| jerk (rad/s^3) | paper SR / TTC / FV / jerk |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, p in paper.items():
            s = summary.get(name)
            ref = " / ".join(str(p.get(k, "-")) for k in ("sr", "ttc", "fv", "jerk"))
            if s is None:
                out.append(f"| {name} | 0 | not run | | | | {ref} |")
                continue
            lo, hi = s["sr_ci95"]
            flo, fhi = s["fv_ci95"]
            out.append(
                f"| {name} | {s['episodes']} | {s['sr']:.1f} [{lo:.0f}, {hi:.0f}] | "
                f"{_fmt(s['ttc_mean'], s['ttc_std'])} | {_fmt(s['fv_mean'], s['fv_std'])} "
                f"[{flo:.1f}, {fhi:.1f}] | {_fmt(s['jerk_mean'], s['jerk_std'])} | {ref} |"
            )
        out.append("")
        # paired against the table's last row (the method), on the table's own task
        base = labels[-1]
        others = [n for n in paper if n != base and n in rows]
        if base in rows and others:
            out.append(f"Paired by seed against `{base}` (variant minus {base}, 95% bootstrap):")
            out.append("")
            out += [paired_line(name, rows[name], rows[base]) for name in others]
            out.append("")
    out += [
        "### Cost of the run",
        "",
        "| variant | episodes | steps/s per worker | episode time (min, summed) | "
        "median planner call (ms) |",
        "|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        if "steps_per_s" in s:
            out.append(
                f"| {name} | {s['episodes']} | {s['steps_per_s']:.1f} | {s['wall_s'] / 60:.1f} "
                f"| {s['plan_ms_median']:.1f} |"
            )
    if episodes and only is None:
        short = {k: episodes - len(v) for k, v in rows.items() if len(v) < episodes}
        expected = dict.fromkeys(
            lab for _, labels in suite_tables(suite, base_task) for lab in labels
        )
        missing = [k for k in expected if k not in rows]
        if short or missing:
            out += [
                "",
                "Missing: "
                + ", ".join(
                    [f"{k} ({n} episodes)" for k, n in short.items()]
                    + [f"{k} (all)" for k in missing]
                ),
            ]
    return "\n".join(out) + "\n"


def figure(
    run: Path | list[Path],
    out: Path,
    seeds: tuple[int, int] | None = None,
    suite: str = "maze-ablations",
    base_task: str = "maze",
) -> Path:
    """Bar chart: SR (bootstrap 95% interval) and mean FV (95% interval) per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tactic.viz import save_figure

    rows = load_rows(run, seeds, base_task=base_task)
    labels = (lab for _, labs in suite_tables(suite, base_task) for lab in labs)
    order = [n for n in dict.fromkeys(labels) if n in rows]
    summ = [summarize(rows[n]) for n in order]
    x = np.arange(len(order))
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for a, key, ci, label in (
        (ax[0], "sr", "sr_ci95", "success rate (%)"),
        (ax[1], "fv_mean", "fv_ci95", "force violations per episode (steps)"),
    ):
        m = np.array([s[key] for s in summ])
        lo = np.array([s[ci][0] for s in summ])
        hi = np.array([s[ci][1] for s in summ])
        colors = ["tab:red" if n == "tactic" else "tab:blue" for n in order]
        a.bar(x, m, yerr=[m - lo, hi - m], color=colors, capsize=3)
        a.set_xticks(x, order, rotation=40, ha="right", fontsize=8)
        a.set_ylabel(label)
    n = max(s["episodes"] for s in summ) if summ else 0
    runs = [run] if isinstance(run, Path) else list(run)
    # one folder: its name; several (one per variant): the folder(s) holding them
    name = runs[0].name if len(runs) == 1 else ", ".join(sorted({r.parent.name for r in runs}))
    fig.suptitle(f"{name}: {n} seeds per variant, 95% bootstrap intervals")
    return save_figure(fig, out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, nargs="+", help="run folder(s) of `tactic eval`")
    p.add_argument("--episodes", type=int, default=30, help="episodes expected per variant")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--figure", type=Path, default=None, help="also write a bar chart (png)")
    p.add_argument("--seeds", type=int, nargs=2, default=None, help="first and last seed to use")
    p.add_argument("--only", nargs="+", default=None, help="these variants only")
    p.add_argument("--suite", default="maze-ablations", help="the registered suite's tables")
    p.add_argument("--task", default="maze", help="the suite's base task (as `tactic eval --task`)")
    a = p.parse_args()
    seeds = tuple(a.seeds) if a.seeds else None
    text = tables(a.run, a.episodes, seeds, a.only, a.suite, a.task)
    if a.figure:
        figure(a.run, a.figure, seeds, a.suite, a.task)
    if a.out:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
