"""Episode metrics of the paper: success rate, time to completion, force violations, jerk.

Two force-violation counts: ``fv`` is the paper's (steps with any *taxel* above F_safe, what
the skin senses) and ``fv_all`` counts steps with any *link's* total contact force above
F_safe, from the simulator, whether or not a pad sensed it. Jerk is reported over the whole
episode and from 1 s on (``jerk_after_1s``), since the start from rest dominates the former.

All functions take per-step arrays of one episode (numpy, time along axis 0), except
:func:`summarize`, which aggregates episode records; a value a record lacks (``None``: the
time to completion of a failed episode) is left out of its mean.
"""

from __future__ import annotations

import numpy as np


def force_violations(forces: np.ndarray, f_safe: float) -> int:
    """FV: number of time steps with any taxel above ``f_safe``; forces (T, N_s) in N."""
    if len(forces) == 0:
        return 0
    return int((forces.max(axis=1) > f_safe).sum())


def link_force_violations(link_force: np.ndarray, f_safe: float) -> int:
    """FV on all links: steps with any link's contact force above ``f_safe``.

    ``link_force`` (T, n_links, 2) N per step and link, (sensed, unsensed) from the
    simulator; their sum is the link's total normal contact force.
    """
    if len(link_force) == 0:
        return 0
    return int((link_force.sum(-1).max(axis=1) > f_safe).sum())


def mean_jerk(actions: np.ndarray, dt: float) -> float:
    """Mean norm of the jerk of the commanded joint velocities, rad/s^3.

    The command ``u`` is a velocity, so jerk is its second time difference:
    ``(u_{t+1} - 2 u_t + u_{t-1}) / dt^2``. actions (T, n); 0 for fewer than 3 steps.
    """
    if len(actions) < 3:
        return 0.0
    j = np.diff(actions, n=2, axis=0) / dt**2
    return float(np.linalg.norm(j, axis=1).mean())


def mean_action_magnitude(actions: np.ndarray) -> float:
    """Mean Euclidean norm of the commanded joint velocity, rad/s."""
    return float(np.linalg.norm(actions, axis=1).mean()) if len(actions) else 0.0


def _values(x) -> np.ndarray:
    """Floats of ``x`` (1-D), without the missing (None) ones."""
    return np.asarray([v for v in x if v is not None], dtype=float)


def mean_std(x) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value, NaN for none); None is skipped."""
    x = _values(x)
    if x.size == 0:
        return float("nan"), float("nan")
    return float(x.mean()), float(x.std(ddof=1) if x.size > 1 else 0.0)


def bootstrap_ci(x, stat=np.mean, n_boot: int = 2000, alpha: float = 0.05, seed: int = 0):
    """Percentile bootstrap (1 - alpha) interval of ``stat`` over episodes."""
    x = _values(x)
    if x.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    boots = stat(x[rng.integers(0, x.size, (n_boot, x.size))], axis=1)
    return float(np.quantile(boots, alpha / 2)), float(np.quantile(boots, 1 - alpha / 2))


def summarize(episodes: list[dict]) -> dict:
    """Aggregate per-episode records into the paper's table entries."""
    succ = [e for e in episodes if e["success"]]
    plan = _values([e["plan_ms_median"] for e in episodes])
    sr = 100.0 * len(succ) / max(len(episodes), 1)
    ttc = mean_std([e["ttc_s"] for e in succ])
    fv = mean_std([e["fv"] for e in episodes])
    out = {
        "episodes": len(episodes),
        "sr": sr,
        "sr_ci95": [100 * v for v in bootstrap_ci([float(e["success"]) for e in episodes])],
        "ttc_mean": ttc[0],
        "ttc_std": ttc[1],
        "fv_mean": fv[0],
        "fv_std": fv[1],
        "fv_ci95": list(bootstrap_ci([e["fv"] for e in episodes])),
        "fv_all_mean": mean_std([e.get("fv_all") for e in episodes])[0],
        "jerk_mean": mean_std([e["jerk"] for e in episodes])[0],
        "jerk_std": mean_std([e["jerk"] for e in episodes])[1],
        "jerk_after_1s_mean": mean_std([e.get("jerk_after_1s") for e in episodes])[0],
        "action_mag_mean": mean_std([e["action_mag"] for e in episodes])[0],
        "max_force_mean": mean_std([e["max_force"] for e in episodes])[0],
        "plan_ms_median": float(np.median(plan)) if plan.size else float("nan"),
    }
    out.update(pooled_force_shares(episodes))
    timed = [e for e in episodes if e.get("wall_s")]
    if timed:  # cost of the run: control steps per wall-clock second, env + rendering included
        out["wall_s"] = float(sum(e["wall_s"] for e in timed))
        out["steps_per_s"] = float(sum(e["steps"] for e in timed) / out["wall_s"])
    return out


def pooled_force_shares(episodes: list[dict]) -> dict:
    """Where the contact force of all ``episodes`` went, pooled by impulse (N s).

    Returns ``sensed_share`` (fraction of all arm contact impulse that landed on a pad; None
    without contact) and ``link_shares`` (per link: share of the impulse and the sensed
    fraction of that link's impulse).
    """
    per_link: dict[str, list[float]] = {}
    for e in episodes:
        for name, (s, u) in (e.get("link_force_Ns") or {}).items():
            acc = per_link.setdefault(name, [0.0, 0.0])
            acc[0] += s
            acc[1] += u
    total = sum(s + u for s, u in per_link.values())
    if total <= 0:
        return {"sensed_share": None, "link_shares": {}}
    return {
        "sensed_share": sum(s for s, _ in per_link.values()) / total,
        "link_shares": {
            n: {"share": (s + u) / total, "sensed_fraction": s / (s + u)}
            for n, (s, u) in sorted(per_link.items(), key=lambda kv: -sum(kv[1]))
        },
    }
