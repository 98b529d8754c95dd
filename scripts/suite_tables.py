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

from tactic.eval.metrics import summarize

# The paper's simulation tables (3D Maze; SR %, TTC s, FV steps, jerk); None = not reported
PAPER = {
    "representation": {
        "tactic-notacnomask": dict(sr=63.5, ttc="20.3 ± 4.7", fv="84.4 ± 53.9"),
        "tactic-notac": dict(sr=72.1, ttc="23.8 ± 8.5", fv="55.1 ± 56.7"),
        "tactic": dict(sr=87.2, ttc="22.4 ± 8.1", fv="39.0 ± 55.9"),
    },
    "sampling": {
        "tactic-nocasa": dict(fv="111.9 ± 71.2", jerk="5.87 ± 2.98"),
        "tactic": dict(fv="39.0 ± 55.9", jerk="2.83 ± 3.23"),
    },
    "rollouts": {
        "tactic-l": dict(sr=64.1, ttc="47.9 ± 13.4", fv="108.3 ± 41.4"),
        "tactic-k": dict(sr=43.6, ttc="71.8 ± 4.3", fv="79.9 ± 38.2"),
        "tactic": dict(sr=87.2, ttc="22.4 ± 8.1", fv="39.0 ± 55.9"),
    },
    "qp": {
        "tactic-noqp": dict(fv="84.3 ± 39.8"),
        "tactic": dict(fv="50.0 ± 20.1"),
    },
    "value": {
        "tactic-novalue": dict(sr=20.0),  # 2/10
        "tactic": dict(sr=60.0),  # 6/10
    },
    "dynamic": {"tactic-k@maze-dynamic": {}, "tactic@maze-dynamic": {}},
}

TITLES = {
    "representation": "Contact-centric representation (paper Tab. modality ablation)",
    "sampling": "Contact-aware sampling (paper Tab. contact-aware results)",
    "rollouts": "Latent / kinematic / hybrid rollouts (paper Tab. hybrid)",
    "qp": "Safety QP (paper appendix Tab. QP ablation; its FV is from multi-contact trials)",
    "value": "Terminal value function (paper appendix: SR over 10 trials)",
    "dynamic": "Dynamic Maze (moving poles; the paper reports no simulated table for it)",
}


def load_rows(
    run: Path | list[Path], seeds: tuple[int, int] | None = None, only: list[str] | None = None
) -> dict[str, list[dict]]:
    """Episode rows per variant label from one or more run folders; ``seeds`` (first, last)
    and ``only`` filter them."""
    rows: dict[str, list[dict]] = {}
    where: dict[str, Path] = {}
    folders = [run] if isinstance(run, Path) else list(run)
    if len({f.resolve() for f in folders}) < len(folders):
        raise ValueError(f"a run folder is named twice in {[str(f) for f in folders]}")
    for folder in folders:
        for f in sorted((folder / "episodes").glob("*/*.json")):
            name = f.parent.name
            if only is not None and name not in only:
                continue
            if where.setdefault(name, folder) != folder:
                raise ValueError(f"variant {name} is in both {where[name]} and {folder}")
            r = json.loads(f.read_text())
            if seeds is None or seeds[0] <= r["seed"] <= seeds[1]:
                rows.setdefault(name, []).append(r)
    # in seed order, as `tactic eval` summarises them (the bootstrap intervals depend on the
    # order: file-name order, 10 before 2, gave other intervals than results.json's)
    return {k: sorted(v, key=lambda r: r["seed"]) for k, v in rows.items()}


def paired_difference(a: list[dict], b: list[dict], key: str, n_boot: int = 4000, seed: int = 0):
    """Mean of ``a - b`` over the seeds both ran, with a paired bootstrap 95% interval."""
    rb = {r["seed"]: float(r[key]) for r in b}
    d = np.array([float(r[key]) - rb[r["seed"]] for r in a if r["seed"] in rb])
    if d.size == 0:
        return float("nan"), float("nan"), float("nan"), 0
    rng = np.random.default_rng(seed)
    boots = d[rng.integers(0, d.size, (n_boot, d.size))].mean(1)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return float(d.mean()), float(lo), float(hi), int(d.size)


def _fmt(m: float, s: float, nd: int = 1) -> str:
    return "-" if m != m else f"{m:.{nd}f} ± {s:.{nd}f}"


def tables(
    run: Path | list[Path],
    episodes: int | None = None,
    seeds: tuple[int, int] | None = None,
    only: list[str] | None = None,
) -> str:
    rows = load_rows(run, seeds, only)
    summary = {k: summarize(v) for k, v in rows.items()}
    out = []
    for key, paper in PAPER.items():
        if only is not None:
            paper = {k: v for k, v in paper.items() if k in only}
            if len(paper) < 2:
                continue
        out += [f"### {TITLES[key]}", ""]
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
        others = [n for n in paper if n != "tactic" and n in rows]
        if "tactic" in rows and others and key != "dynamic":
            out.append("Paired by seed against `tactic` (variant minus tactic, 95% bootstrap):")
            out.append("")
            for name in others:
                sr = paired_difference(rows[name], rows["tactic"], "success")
                fv = paired_difference(rows[name], rows["tactic"], "fv")
                jk = paired_difference(rows[name], rows["tactic"], "jerk")
                fva = ""
                if all("fv_all" in r for r in rows[name] + rows["tactic"]):
                    a = paired_difference(rows[name], rows["tactic"], "fv_all")
                    fva = f", FV-all {a[0]:+.1f} [{a[1]:+.1f}, {a[2]:+.1f}]"
                out.append(
                    f"- {name}: SR {100 * sr[0]:+.1f} points [{100 * sr[1]:+.1f}, "
                    f"{100 * sr[2]:+.1f}], FV {fv[0]:+.1f} [{fv[1]:+.1f}, {fv[2]:+.1f}]{fva}, "
                    f"jerk {jk[0]:+.1f} [{jk[1]:+.1f}, {jk[2]:+.1f}] over {sr[3]} seeds"
                )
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
        missing = [k for p in PAPER.values() for k in p if k not in rows]
        if short or missing:
            out += [
                "",
                "Missing: "
                + ", ".join(
                    [f"{k} ({n} episodes)" for k, n in short.items()]
                    + [f"{k} (all)" for k in dict.fromkeys(missing)]
                ),
            ]
    return "\n".join(out) + "\n"


def figure(run: Path | list[Path], out: Path, seeds: tuple[int, int] | None = None) -> Path:
    """Bar chart: SR (bootstrap 95% interval) and mean FV (95% interval) per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tactic.viz import save_figure

    rows = load_rows(run, seeds)
    order = [n for n in dict.fromkeys(k for p in PAPER.values() for k in p) if n in rows]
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
    a = p.parse_args()
    seeds = tuple(a.seeds) if a.seeds else None
    text = tables(a.run, a.episodes, seeds, a.only)
    if a.figure:
        figure(a.run, a.figure, seeds)
    if a.out:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
