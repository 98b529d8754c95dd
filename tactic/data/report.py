"""Human-readable summaries of a dataset: a text report and a plot (``tactic data info``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tactic import keys
from tactic.data.storage import EpisodeStore


def _vec(x, fmt: str = "{:+.3f}") -> str:
    return "[" + " ".join(fmt.format(v) for v in x) + "]"


def format_info(store: EpisodeStore) -> str:
    """A text summary of an opened dataset: episodes, durations, contact, stats, ``k_spr``."""
    meta, stats = store.meta, store.stats or {}
    dt = meta["control"]["dt_s"]
    img = meta.get("image_size")
    lines = [
        f"dataset {store.root}",
        f"  task {meta['task']}, robot {meta['robot']['name']} ({meta['robot']['n_dof']} dof, "
        f"{meta['robot']['n_taxels']} taxels, layout sha256 {meta['taxel_layout']['sha256'][:12]})",
        f"  control {meta['control']['rate_hz']:.0f} Hz, images "
        + (f"{img[0]}x{img[1]}" if img else "none")
        + f", seed {meta['seed']}, collected with tactic {meta['versions'].get('tactic')}",
        f"  episodes {len(store)}, rows {int(store.rows.sum())}, "
        f"duration {float((store.rows - 1).sum() * dt):.1f} s",
    ]
    summ = stats.get("summary", {}).get("kinds", {})
    if summ:
        head = (f"  {'kind':<7}{'eps':>5}{'rows':>8}{'mean s':>8}{'min s':>7}{'max s':>7}"
                f"{'success':>9}{'contact':>9}{'taxels':>8}{'FV rows':>9}{'max F':>7}"
                f"{'accept':>8}")  # fmt: skip
        lines += ["", head]
        for kind, s in summ.items():
            d = s["duration_s"]
            lines.append(
                f"  {kind:<7}{s['episodes']:>5}{s['rows']:>8}{d['mean']:>8.1f}{d['min']:>7.1f}"
                f"{d['max']:>7.1f}{s['success_rate']:>9.0%}{s['contact_fraction']:>9.1%}"
                f"{s['mean_taxels_in_contact']:>8.2f}{s['force_violation_fraction']:>9.2%}"
                f"{s['max_force']:>7.1f}{s['acceptance_rate']:>8.0%}"
            )
        lines.append(
            "  (contact: rows with any taxel > 0.5 N; taxels: mean taxels in contact; "
            "FV: rows above F_safe; accept: accepted / attempts with a plan)"
        )
    norm = stats.get("normalization")
    if norm:
        lines += ["", "  normalisation (mean / std per dimension):"]
        for name in ("action", "q", "qd"):
            lines.append(f"    {name:<8} mean {_vec(norm[name]['mean'])}")
            lines.append(f"    {'':<8} std  {_vec(norm[name]['std'], '{:.3f}')}")
        t = norm["tactile"]
        lines.append(f"    tactile  mean {np.mean(t['mean']):.3f} N, max std "
                     f"{np.max(t['std']):.3f} N, max {np.max(t['max']):.1f} N")  # fmt: skip
    k = stats.get("k_spr")
    if k:
        lines += [
            "",
            f"  k_spr {k['k_spr']:.1f} N/m (rms {k['rms']:.2f} N, r2 {k['r2']:.2f}, "
            f"{k['n']} samples in {k['n_segments']} contact runs, f_min {k['f_min']} N)",
        ]
    hist = stats.get("summary", {}).get("force_histogram")
    if hist:
        lines += ["", "  force histogram (max taxel force per row):"]
        counts = np.asarray(hist["counts"])
        edges = hist["edges_N"]
        scale = 40 / max(1, counts.max())
        for i, c in enumerate(counts):
            hi = "inf" if edges[i + 1] == float("inf") else f"{edges[i + 1]:.0f}"
            lines.append(f"    {edges[i]:>4.0f}-{hi:<4} N {c:>7} {'#' * int(np.ceil(c * scale))}")
    return "\n".join(lines)


def plot_info(store: EpisodeStore, path: str | Path) -> Path:
    """Save a figure: force histogram, episode durations, goal distance over time by kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tactic.viz import save_figure

    dt = store.meta["control"]["dt_s"]
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    colours = {"expert": "tab:blue", "random": "tab:orange"}
    for kind, c in colours.items():
        idx = [i for i, e in enumerate(store.entries) if e["kind"] == kind]
        if not idx:
            continue
        fmax = np.concatenate([store[i].get(keys.TACTILE).numpy().max(1) for i in idx])
        ax[0].hist(fmax[fmax > 0.5], bins=40, alpha=0.6, color=c, label=kind)
        ax[1].hist((store.rows[idx] - 1) * dt, bins=20, alpha=0.6, color=c, label=kind)
        for i in idx:
            g = store[i].get(keys.GOAL_DIST).numpy()[:, 0]
            ax[2].plot(np.arange(len(g)) * dt, g, color=c, alpha=0.4, lw=0.8)
    f_safe = store.meta["control"]["f_safe_N"]
    ax[0].axvline(f_safe, color="k", ls="--", lw=1, label="F_safe")
    ax[0].set(xlabel="max taxel force per row in contact, N", ylabel="rows")
    if any(p.get_height() > 0 for p in ax[0].patches):
        ax[0].set_yscale("log")
    ax[1].set(xlabel="episode duration, s", ylabel="episodes")
    ax[2].set(xlabel="time, s", ylabel="end-effector distance to goal, m")
    for a in ax[:2]:
        a.legend()
    fig.suptitle(str(store.root))
    return save_figure(fig, path)
