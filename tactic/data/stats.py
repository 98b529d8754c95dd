"""Dataset statistics: normalisation, the ``k_spr`` fit from recorded contacts, a summary.

All of it is computed once after collection and stored in ``stats.json`` next to the data,
so a model trained on the dataset (and its checkpoint) carries the same numbers.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tensordict import TensorDict

from tactic import keys
from tactic.data.schema import STAT_KEYS
from tactic.data.storage import STATS_FILE, EpisodeStore, check_values, write_json_atomic

log = logging.getLogger(__name__)

FORCE_BINS = tuple(float(x) for x in range(0, 32, 2))  # N, histogram edges of the taxel force


def _action_rows(td: TensorDict) -> np.ndarray:
    """Rows whose action was executed (all but the episode's final, padded row)."""
    n = td.batch_size[0]
    return np.arange(n - 1) if n > 1 else np.arange(0)


def normalization_stats(episodes: Sequence[TensorDict], min_std: float = 1e-6) -> dict:
    """Per-dimension mean / std / min / max of actions, q, qd, forces, ee_pos, progress.

    Statistics pool every row of every episode (float64 accumulation); actions exclude each
    episode's final row, which holds no executed command.

    Args:
        episodes: (rows,) TensorDicts with the keys of :data:`tactic.data.schema.STAT_KEYS`.
        min_std: lower bound of the reported ``std`` (constant dimensions, e.g. no contact).

    Returns:
        name -> {"mean", "std", "min", "max": lists, "count": int}.
    """
    out = {}
    for name, key in STAT_KEYS.items():
        s = s2 = None
        lo = hi = None
        count = 0
        for td in episodes:
            x = td.get(key)
            if name == "action":
                x = x[: max(td.batch_size[0] - 1, 0)]
            x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
            if not len(x):
                continue
            s = x.sum(0) if s is None else s + x.sum(0)
            s2 = (x * x).sum(0) if s2 is None else s2 + (x * x).sum(0)
            lo = x.min(0) if lo is None else np.minimum(lo, x.min(0))
            hi = x.max(0) if hi is None else np.maximum(hi, x.max(0))
            count += len(x)
        if not count:
            raise ValueError(f"no rows to compute statistics of {name!r}")
        mean = s / count
        var = np.maximum(s2 / count - mean**2, 0.0)
        out[name] = {
            "mean": mean.tolist(),
            "std": np.maximum(np.sqrt(var), min_std).tolist(),
            "min": lo.tolist(),
            "max": hi.tolist(),
            "count": count,
        }
    return out


def contact_segments(
    force: np.ndarray, f_min: float, max_len: int, max_gap: int = 0
) -> list[tuple[int, int]]:
    """[onset, end) index pairs of the runs where a (T,) force trace exceeds ``f_min`` N.

    A run starts at a row above ``f_min`` and ends after its last row above it; gaps of up to
    ``max_gap`` rows at or below ``f_min`` inside a run are bridged (a sliding contact flickers
    between neighbouring pads and bare link); a run is cut ``max_len`` rows after its onset.
    """
    above = np.flatnonzero(np.asarray(force) > f_min)
    out = []
    i = 0
    while i < len(above):
        t0 = last = int(above[i])
        i += 1
        while i < len(above) and above[i] - last <= max_gap + 1 and above[i] - t0 < max_len:
            last = int(above[i])
            i += 1
        out.append((t0, last + 1))
    return out


def fit_k_spr(
    episodes: Sequence[TensorDict],
    robot=None,
    f_min: float = 2.0,
    max_len: int = 80,
    min_len: int = 3,
    max_gap: int = 3,
) -> dict:
    """Fit the force cost's spring ``F - F_onset = k_spr * delta`` on recorded contacts.

    For every taxel and every contact run (:func:`contact_segments`), the compression
    ``delta`` is accumulated along the normal frozen at onset with the Jacobian at each
    recorded ``q`` (:func:`tactic.calibration.compression_from_trajectory`, the planner's
    model, paper App. E), and all runs are pooled into one least-squares fit through the
    origin (:func:`tactic.calibration.fit_spring_stiffness`). Unlike the calibration pushes,
    these are whatever contacts the drivers made (sliding, several pads, moving poles), so
    the residual is larger; both numbers are stored.

    Args:
        episodes: (rows,) TensorDicts with ``keys.Q`` and ``keys.TACTILE``.
        robot: kinematics (``load_robot()`` in float64 when None).
        f_min: N, contact onset threshold (the planner's ``f_min``).
        max_len: rows, a run is cut after this many rows (2 s at 40 Hz).
        min_len: rows, shorter runs are ignored.
        max_gap: rows, reading gaps bridged inside a run; rows at or below ``f_min`` are not
            fitted (the compression still accumulates through them).

    Returns:
        ``k_spr`` N/m, ``rms`` N residual, ``r2``, ``n`` samples, ``n_segments``, ``f_min``,
        ``method``; ``k_spr`` is NaN (with ``error``) when the data hold too little contact.
    """
    from tactic.calibration import compression_from_trajectory, fit_spring_stiffness
    from tactic.robots import load_robot

    robot = robot or load_robot()
    comp, force, off = [], [], []
    n_seg = 0
    for td in episodes:
        q = np.asarray(td.get(keys.Q), dtype=np.float64)
        f_all = np.asarray(td.get(keys.TACTILE), dtype=np.float64)
        for k in np.flatnonzero(f_all.max(0) > f_min):
            for t0, end in contact_segments(f_all[:, k], f_min, max_len, max_gap):
                if end - t0 < min_len:
                    continue
                d = compression_from_trajectory(q[t0:end], 0, robot=robot, taxel=int(k))
                comp.append(d[1:])
                force.append(f_all[t0 + 1 : end, k])
                off.append(np.full(end - t0 - 1, f_all[t0, k]))
                n_seg += 1
    base = {"f_min": f_min, "n_segments": n_seg, "method": "tactic.calibration, pooled runs"}
    if not comp:
        return {
            **base,
            "k_spr": float("nan"),
            "rms": float("nan"),
            "r2": float("nan"),
            "n": 0,
            "error": "no contact runs above f_min",
        }
    try:
        fit = fit_spring_stiffness(
            np.concatenate(comp),
            np.concatenate(force),
            force_offset=np.concatenate(off),
            f_threshold=f_min,
        )
    except ValueError as e:
        return {
            **base,
            "k_spr": float("nan"),
            "rms": float("nan"),
            "r2": float("nan"),
            "n": 0,
            "error": str(e),
        }
    return {**base, **fit}


def summary(
    episodes: Sequence[TensorDict],
    entries: Sequence[dict],
    dt: float,
    f_safe: float,
    f_contact: float = 0.5,
) -> dict:
    """Episode counts, durations, success, contact and force statistics of a dataset.

    Args:
        episodes: (rows,) TensorDicts.
        entries: matching ``episode.json`` dicts (``kind``, ``success``, ``attempts``...).
        dt: s, control period.
        f_safe: N, force violation threshold.
        f_contact: N, a taxel reading above this counts as contact.
    """
    out: dict = {"kinds": {}}
    fmax_all = []
    for kind in sorted({e["kind"] for e in entries}):
        idx = [i for i, e in enumerate(entries) if e["kind"] == kind]
        rows = np.array([episodes[i].batch_size[0] for i in idx])
        f = np.concatenate([np.asarray(episodes[i].get(keys.TACTILE)) for i in idx])
        fmax = f.max(1)
        fmax_all.append(fmax)
        att = [a for i in idx for a in entries[i].get("attempts", [])]
        planned = [a for a in att if a.get("planned")]
        out["kinds"][kind] = {
            "episodes": len(idx),
            "rows": int(rows.sum()),
            "duration_s": {
                "total": float((rows - 1).sum() * dt),
                "mean": float((rows - 1).mean() * dt),
                "min": float((rows.min() - 1) * dt),
                "max": float((rows.max() - 1) * dt),
            },
            "success_rate": float(np.mean([entries[i]["success"] for i in idx])),
            "contact_fraction": float((fmax > f_contact).mean()),
            "mean_taxels_in_contact": float((f > f_contact).sum(1).mean()),
            "force_violation_fraction": float((fmax > f_safe).mean()),
            "max_force": float(fmax.max()),
            "attempts": len(att),
            "attempts_with_plan": len(planned),
            "acceptance_rate": float(len(idx) / len(planned)) if planned else float("nan"),
        }
    fm = np.concatenate(fmax_all) if fmax_all else np.zeros(0)
    edges = list(FORCE_BINS) + [float("inf")]
    hist, _ = np.histogram(fm, bins=np.array(edges))
    out["force_histogram"] = {
        "edges_N": edges,
        "counts": hist.tolist(),
        "of": "max taxel force per row",
    }
    return out


def write_stats(root: str | Path) -> dict:
    """Compute and store ``stats.json`` of the dataset at ``root`` (all indexed episodes).

    Every floating-point value of every episode is checked first (:func:`check_values
    <tactic.data.storage.check_values>`): statistics are never computed from NaN, inf or
    overwritten (``|x| > 1e6``) data.

    Raises:
        DatasetError: naming the episode and field of a non-finite value (nothing written).
    """
    from tactic.robots import load_robot

    root = Path(root)
    store = EpisodeStore(root)
    if not len(store):
        return {}
    for name, td in zip(store.names, store.episodes, strict=True):
        check_values(td, name)
    meta = store.meta
    stats = {
        "normalization": normalization_stats(store.episodes),
        "k_spr": fit_k_spr(
            store.episodes, robot=load_robot(meta["robot"]["name"], skin=meta["robot"].get("skin"))
        ),
        "summary": summary(
            store.episodes, store.entries, meta["control"]["dt_s"], meta["control"]["f_safe_N"]
        ),
        "episodes": len(store),
        "rows": int(store.rows.sum()),
    }
    write_json_atomic(root / STATS_FILE, stats)
    return stats
