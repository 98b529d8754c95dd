"""Episode metrics of the paper: success rate, time to completion, force violations, jerk.

Two force-violation counts: ``fv`` is the paper's (steps with any *taxel* above F_safe, what
the skin senses) and ``fv_all`` counts steps with any *link's* total contact force above
F_safe, from the simulator, whether or not a pad sensed it. Jerk is reported over the whole
episode and from 1 s on (``jerk_after_1s``), since the start from rest dominates the former.

Tasks with a person (Bed Bathing) add what the robot does to them: the wipe coverage
(:func:`wipe_coverage`: which points of the wipe path came under a tool's face while it
pressed with a force inside the wipe band) and the person's contact forces
(:func:`person_force_metrics`: the person-force violation count, steps where one robot
body, link or tool, pushes on the person with more than F_safe, beside the skin's FV; the
largest such force; the tool's force while it touches and the share of that time inside
the band).

Tasks with particles (Granular) score particle sets by the Chamfer distance
(:func:`chamfer_distance`, batched in torch, for predicted against true sets as well as final
against target; :func:`chamfer_distance_np` for one pair in NumPy, what the environment
reports) and an episode by its final Chamfer distance to the target pile
(:func:`granular_metrics`).

All functions take per-step arrays of one episode (numpy, time along axis 0), except
:func:`summarize`, which aggregates episode records; a value a record lacks (``None``: the
time to completion of a failed episode) is left out of its mean.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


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


def wipe_coverage(
    points: np.ndarray,
    face_center: np.ndarray,
    face_rot: np.ndarray,
    face_half: tuple[float, float],
    depth: float,
    tool_force: np.ndarray,
    band: tuple[float, float],
) -> np.ndarray:
    """Which wipe points a tool's face covered, (K,) bool.

    Point ``p`` is covered when at some step ``t`` the tool's normal force on the limb
    ``f_t`` lies in ``band`` (``lo <= f_t <= hi``: enough to wipe, at most the comfort limit)
    and ``p`` lies under the tool's face: in the face's frame (origin at its centre, x and y
    along its sides, z out of it) ``|x| <= hx``, ``|y| <= hy`` and ``|z| <= depth``.

    Args:
        points: (K, 3) m, or (T, K, 3) when they move (a skin that sinks under the tool).
        face_center: (T, 3) m. face_rot: (T, 3, 3), columns the face's x, y, z axes.
        face_half: (hx, hy) m, the face's half sides. depth: m, how far off the face plane a
            point still counts (the sponge is soft).
        tool_force: (T,) N. band: (lo, hi) N.

    Examples:
        >>> p = np.array([[0.03, 0.02, 0.01], [0.05, 0.0, 0.0]])
        >>> wipe_coverage(p, np.zeros((1, 3)), np.eye(3)[None], (0.035, 0.025), 0.02,
        ...               np.array([5.0]), (2.0, 15.0))
        array([ True, False])
    """
    c = np.asarray(face_center, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(face_rot, dtype=np.float64).reshape(-1, 3, 3)
    f = np.asarray(tool_force, dtype=np.float64).reshape(-1)
    pts = np.asarray(points, dtype=np.float64)
    pts = np.broadcast_to(pts, (len(f), *pts.shape[-2:])) if pts.ndim == 2 else pts
    ok = (f >= band[0]) & (f <= band[1])
    if not ok.any():
        return np.zeros(pts.shape[-2], dtype=bool)
    local = np.einsum("tji,tkj->tki", R[ok], pts[ok] - c[ok][:, None, :])  # (T', K, 3)
    inside = (
        (np.abs(local[..., 0]) <= face_half[0])
        & (np.abs(local[..., 1]) <= face_half[1])
        & (np.abs(local[..., 2]) <= depth)
    )
    return inside.any(0)


def person_force_metrics(
    person_force: np.ndarray, tool_force: np.ndarray, f_safe: float, f_min: float | None = None
) -> dict:
    """What the robot did to the person over one episode.

    Args:
        person_force: (T,) N per step: the largest normal force one robot body (a link or the
            tool) exerts on the person.
        tool_force: (T,) N per step: the tool's normal force on the wiped limb.
        f_safe: N, the comfort limit (the wipe band's top). f_min: N, the band's bottom
            (None: no band share).

    Returns:
        ``person_fv`` (steps with ``person_force > f_safe``), ``person_force_max`` (N),
        ``tool_contact_share`` (share of the steps with tool contact), ``tool_force_mean``
        (N, over the steps with tool contact; None without any) and ``tool_band_share``
        (share of those steps with ``f_min <= tool_force <= f_safe``; None without contact
        or band).

    Examples:
        >>> m = person_force_metrics(np.array([0.0, 4.0, 20.0]), np.array([0.0, 4.0, 20.0]),
        ...                          15.0, 2.0)
        >>> m["person_fv"], m["person_force_max"], m["tool_force_mean"], m["tool_band_share"]
        (1, 20.0, 12.0, 0.5)
    """
    pf = np.asarray(person_force, dtype=np.float64).reshape(-1)
    tf = np.asarray(tool_force, dtype=np.float64).reshape(-1)
    touch = tf > 0
    band = None
    if f_min is not None and touch.any():
        band = float(((tf[touch] >= f_min) & (tf[touch] <= f_safe)).mean())
    return {
        "person_fv": int((pf > f_safe).sum()),
        "person_force_max": float(pf.max()) if len(pf) else 0.0,
        "tool_contact_share": float(touch.mean()) if len(tf) else 0.0,
        "tool_force_mean": float(tf[touch].mean()) if touch.any() else None,
        "tool_band_share": band,
    }


def chamfer_distance(
    a: torch.Tensor, b: torch.Tensor, squared: bool = False, chunk: int = 4096
) -> torch.Tensor:
    """Symmetric Chamfer distance between point sets, batched: (B, N, D) x (B, M, D) -> (B,).

    ``CD(A, B) = 1/2 (mean_{a in A} min_{b in B} d(a, b) + mean_{b in B} min_{a in A} d(a, b))``
    with ``d`` the Euclidean distance (metres for positions in metres), or its square with
    ``squared=True`` (m^2; the form many point-cloud losses use). Leading dimensions beyond
    one batch dimension are allowed (``(..., N, D)``); sets of one batch need not be the same
    size as each other (N != M). Gradients flow to both sets. ``chunk`` rows of ``a`` are
    compared at a time, so memory stays ``O(chunk M)`` per batch entry.

    Examples:
        >>> import torch
        >>> a = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
        >>> b = torch.tensor([[[0.0, 0.0, 0.0]]])
        >>> chamfer_distance(a, b)  # (mean(0, 1) + mean(0)) / 2
        tensor([0.2500])
    """
    import torch

    if a.shape[-1] != b.shape[-1] or a.shape[:-2] != b.shape[:-2]:
        raise ValueError(f"point sets must share batch and point dimensions, got "
                         f"{tuple(a.shape)} and {tuple(b.shape)}")  # fmt: skip
    if a.shape[-2] == 0 or b.shape[-2] == 0:
        raise ValueError("the Chamfer distance needs at least one point in each set")
    a_to_b = []  # (..., n_chunk) nearest squared distances of a's points to b
    b_to_a = None  # (..., M) running minimum over a's chunks
    for i in range(0, a.shape[-2], chunk):
        d2 = _sq_dists(a[..., i : i + chunk, :], b)  # (..., n, M)
        a_to_b.append(d2.min(-1).values)
        m = d2.min(-2).values
        b_to_a = m if b_to_a is None else torch.minimum(b_to_a, m)
    da, db = torch.cat(a_to_b, -1), b_to_a
    if not squared:
        da, db = _safe_sqrt(da), _safe_sqrt(db)
    return 0.5 * (da.mean(-1) + db.mean(-1))


def _safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """``sqrt(x)`` for ``x >= 0`` whose gradient at 0 is 0, not infinite (coinciding points)."""
    import torch

    pos = x > 0
    return torch.where(pos, torch.where(pos, x, torch.ones_like(x)).sqrt(), torch.zeros_like(x))


def _sq_dists(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances (..., N, M) between (..., N, D) and (..., M, D), by
    differences (exact at zero, unlike the ``|a|^2 + |b|^2 - 2 a.b`` expansion)."""
    return ((a[..., :, None, :] - b[..., None, :, :]) ** 2).sum(-1)


def chamfer_distance_np(a: np.ndarray, b: np.ndarray, squared: bool = False) -> float:
    """:func:`chamfer_distance` of one pair of point sets (N, D) and (M, D) in NumPy
    (float64); what the Granular environment reports each step."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)  # (N, M)
    da, db = d2.min(1), d2.min(0)
    if not squared:
        da, db = np.sqrt(da), np.sqrt(db)
    return float(0.5 * (da.mean() + db.mean()))


def granular_metrics(chamfer: np.ndarray, threshold: float) -> dict:
    """The Granular episode metrics from its per-step Chamfer distances ``chamfer`` (T,) m to
    the target pile (``keys.GOAL_DIST``, the first entry the initial state's).

    Returns ``chamfer_final`` (m, the last step's), ``chamfer_initial`` (m),
    ``chamfer_reduction`` (share of the initial distance removed, ``1 - final / initial``)
    and ``chamfer_success`` (final at most ``threshold`` m, the task's ``success_chamfer``).

    Examples:
        >>> m = granular_metrics(np.array([0.08, 0.05, 0.02]), 0.03)
        >>> m["chamfer_final"], m["chamfer_success"], round(m["chamfer_reduction"], 3)
        (0.02, True, 0.75)
    """
    c = np.asarray(chamfer, dtype=np.float64).reshape(-1)
    if len(c) == 0:
        raise ValueError("no Chamfer distances: an episode has at least its initial state")
    return {
        "chamfer_final": float(c[-1]),
        "chamfer_initial": float(c[0]),
        "chamfer_reduction": float(1.0 - c[-1] / c[0]) if c[0] > 0 else 0.0,
        "chamfer_success": bool(c[-1] <= threshold),
    }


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


def paired_difference(a: list[dict], b: list[dict], key: str, n_boot: int = 4000, seed: int = 0):
    """Mean of ``a[key] - b[key]`` over the seeds both ran, with a paired bootstrap 95% interval.

    ``a`` and ``b`` are episode records (``seed`` and ``key`` each); a seed only one of them
    ran is left out. Returns ``(mean, low, high, n_seeds)`` (NaNs and 0 without common seeds).

    Examples:
        >>> a = [dict(seed=s, success=1.0) for s in range(4)]
        >>> b = [dict(seed=s, success=float(s < 2)) for s in range(3)]
        >>> paired_difference(a, b, "success")[::3]
        (0.3333333333333333, 3)
    """
    rb = {r["seed"]: float(r[key]) for r in b}
    d = np.array([float(r[key]) - rb[r["seed"]] for r in a if r["seed"] in rb])
    if d.size == 0:
        return float("nan"), float("nan"), float("nan"), 0
    rng = np.random.default_rng(seed)
    boots = d[rng.integers(0, d.size, (n_boot, d.size))].mean(1)
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return float(d.mean()), float(lo), float(hi), int(d.size)


def paired_line(name: str, a: list[dict], b: list[dict]) -> str:
    """One markdown bullet: ``a - b`` paired by seed for SR (points), FV, FV-all (when every
    record has it) and jerk, each with its 95% bootstrap interval."""
    sr = paired_difference(a, b, "success")
    fv = paired_difference(a, b, "fv")
    jk = paired_difference(a, b, "jerk")
    fva = ""
    if all("fv_all" in r for r in a + b):
        x = paired_difference(a, b, "fv_all")
        fva = f", FV-all {x[0]:+.1f} [{x[1]:+.1f}, {x[2]:+.1f}]"
    return (
        f"- {name}: SR {100 * sr[0]:+.1f} points [{100 * sr[1]:+.1f}, {100 * sr[2]:+.1f}], "
        f"FV {fv[0]:+.1f} [{fv[1]:+.1f}, {fv[2]:+.1f}]{fva}, "
        f"jerk {jk[0]:+.1f} [{jk[1]:+.1f}, {jk[2]:+.1f}] over {sr[3]} seeds"
    )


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
    if any("coverage" in e for e in episodes):  # a task with a person (Bed Bathing)
        # summary entry <- the episode entry averaged (episodes without a value skipped)
        for k, e_k in (("coverage_mean", "coverage"), ("person_fv_mean", "person_fv"),
                       ("person_force_max_mean", "person_force_max"),
                       ("tool_force_mean", "tool_force_mean"),
                       ("tool_band_share_mean", "tool_band_share")):  # fmt: skip
            out[k] = mean_std([e.get(e_k) for e in episodes])[0]
        out["person_fv_std"] = mean_std([e.get("person_fv") for e in episodes])[1]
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
