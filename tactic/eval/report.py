"""Reports of evaluation runs: markdown tables, CSV/JSON files, plots and videos.

Every file is written atomically (:mod:`tactic.eval.files`); JSON holds no NaN tokens.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from tactic.eval.files import atomic_path, write_json_atomic


def _num(x, fmt: str = ".1f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and x != x) else format(x, fmt)


def markdown_table(rows: dict[str, dict]) -> str:
    """One line per controller: SR, TTC, both FV counts, jerk (whole and after 1 s), the
    share of contact force the skin sensed, action magnitude and planning time.

    FV counts steps with any taxel above F_safe (the paper's, what the skin senses); FV-all
    steps with any link's simulated contact force above F_safe. Jerk in rad/s^3.
    """
    head = (
        "| controller | episodes | SR (%) [95% CI] | TTC (s) | FV (steps) | FV-all (steps) "
        "| jerk | jerk after 1 s | sensed force (%) | mean action (rad/s) | plan (ms) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for name, s in rows.items():
        sensed = s.get("sensed_share")
        lines.append(
            f"| {name} | {s['episodes']} | {s['sr']:.1f} [{s['sr_ci95'][0]:.0f}, "
            f"{s['sr_ci95'][1]:.0f}] | {_num(s['ttc_mean'])} ± {_num(s['ttc_std'])} | "
            f"{s['fv_mean']:.1f} ± {s['fv_std']:.1f} | {_num(s.get('fv_all_mean'))} | "
            f"{s['jerk_mean']:.1f} | {_num(s.get('jerk_after_1s_mean'))} | "
            f"{_num(None if sensed is None else 100 * sensed, '.0f')} | "
            f"{s['action_mag_mean']:.2f} | {_num(s['plan_ms_median'])} |"
        )
    return "\n".join(lines)


def person_table(rows: dict[str, dict]) -> str:
    """Per controller, for a task with a person (Bed Bathing): wipe coverage, the
    person-force violations (steps with one robot body pushing on the person above F_safe),
    the largest such force, the tool's force while touching and its share inside the wipe
    band; empty for tasks without a person."""
    rows = {n: s for n, s in rows.items() if "coverage_mean" in s}
    if not rows:
        return ""
    lines = [
        "| controller | coverage (%) | person FV (steps) | max person force (N) "
        "| tool force (N) | tool force in band (%) |\n|---|---|---|---|---|---|"
    ]
    for name, s in rows.items():
        band = s.get("tool_band_share_mean")
        lines.append(
            f"| {name} | {_num(100 * s['coverage_mean'], '.0f')} | "
            f"{_num(s.get('person_fv_mean'))} ± {_num(s.get('person_fv_std'))} | "
            f"{_num(s.get('person_force_max_mean'))} | {_num(s.get('tool_force_mean'))} | "
            f"{_num(None if band is None else 100 * band, '.0f')} |"
        )
    return "\n".join(lines)


def link_share_table(rows: dict[str, dict]) -> str:
    """Per controller, where the contact force went: share of the impulse per link (%) and,
    in parentheses, the fraction of that link's force a pad sensed (%)."""
    links = list(dict.fromkeys(n for s in rows.values() for n in s.get("link_shares", {})))
    if not links:
        return ""
    head = "| controller | " + " | ".join(links) + " |\n|---|" + "---|" * len(links)
    lines = [head]
    for name, s in rows.items():
        sh = s.get("link_shares", {})
        cells = [
            f"{100 * sh[n]['share']:.0f} ({100 * sh[n]['sensed_fraction']:.0f})" if n in sh else ""
            for n in links
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_csv(path: Path, records: list[dict]) -> None:
    """One row per record (the union of their keys; missing values and None are empty)."""
    if not records:
        return
    fields = list(dict.fromkeys(k for r in records for k in r))  # rows of older runs lack some
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(records)


def write_json(path: Path, obj) -> None:
    """``obj`` as standard JSON: non-finite floats become null (see ``finite_json``)."""
    write_json_atomic(path, obj)


def plot_episode(arrays: dict, dt: float, f_safe: float, out: Path, title: str = "") -> Path:
    """Taxel forces against F_safe and end-effector distance to goal over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tactic.viz import save_figure

    f = arrays["forces"]
    t = np.arange(len(f)) * dt
    fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    ax[0].plot(t, f, lw=0.8)
    ax[0].plot(t, arrays["unsensed"], "k:", lw=0.8, label="unsensed (uncovered links)")
    ax[0].axhline(f_safe, color="r", ls="--", lw=1.2, label=f"F_safe = {f_safe:g} N")
    ax[0].set_ylabel("taxel force (N)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, arrays["goal_dist"], "b")
    ax[1].set_ylabel("EE distance to goal (m)")
    ax[1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    return save_figure(fig, out)


def write_video(
    frames: list[np.ndarray], forces: np.ndarray, f_safe: float, out: Path, fps: int = 40
) -> Path:
    """mp4 of RGB frames with a taxel-force bar overlay (red above F_safe)."""
    import cv2

    with atomic_path(out, keep_suffix=True) as tmp:  # OpenCV picks the container by suffix
        _write_video(cv2, tmp, frames, forces, f_safe, fps)
    return out


def _write_video(cv2, out: Path, frames, forces, f_safe: float, fps: int) -> None:
    h, w = frames[0].shape[:2]
    scale = max(1, 320 // h)
    H, W = h * scale, w * scale
    bar_h = 60
    vw = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H + bar_h))
    n = forces.shape[1]
    top = max(f_safe * 1.5, 1.0)
    for img, f in zip(frames, forces, strict=False):
        big = cv2.resize(img, (W, H), interpolation=cv2.INTER_NEAREST)
        canvas = np.full((H + bar_h, W, 3), 255, np.uint8)
        canvas[:H] = big
        bw = W / n
        for k in range(n):
            hk = int(min(f[k] / top, 1.0) * (bar_h - 4))
            color = (220, 30, 30) if f[k] > f_safe else (40, 120, 220)
            x0 = int(k * bw) + 1
            cv2.rectangle(
                canvas, (x0, H + bar_h - 2 - hk), (int((k + 1) * bw) - 1, H + bar_h - 2), color, -1
            )
        ys = H + bar_h - 2 - int(f_safe / top * (bar_h - 4))
        cv2.line(canvas, (0, ys), (W, ys), (255, 0, 0), 1)
        vw.write(cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR))
    vw.release()
