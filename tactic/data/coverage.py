"""Does a dataset cover the actions and contacts the planner queries? (``tactic data coverage``)

A world model trained offline is only trusted where its data are. This module compares

- the dataset's *executed* actions (every row but each episode's zero padding row) with
- the planner's own candidate actions: the ``MPPI.sample`` batches (N, H, n) drawn on real
  planning states, reached by running the controller closed loop on the dataset's task,

per joint (mean, std, 1/5/50/95/99 % percentiles, and the fraction of candidate entries
outside the dataset's ``mean +- 3 std`` and outside its 0.5-99.5 % range), and reports the
contact regimes of the dataset and of the visited planning states (maximum taxel force per
row, fraction of rows with any taxel above ``f_min`` and above ``F_safe``).

The statistics are pure NumPy functions; :func:`planner_candidates` takes a controller built
by the caller (``tactic.data`` never imports the planners; :mod:`tactic.cli.data` builds it).

Examples:
    >>> a = np.random.default_rng(0).normal(size=(1000, 2))
    >>> out = outside_fractions(a, 10 * a)
    >>> 0.7 < out["sigma"]["all"] < 0.9
    True
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from tactic import keys
from tactic.data.storage import DatasetError, EpisodeStore

PERCENTILES = (1.0, 5.0, 50.0, 95.0, 99.0)  # %, reported per joint
RANGE = (0.5, 99.5)  # %, the dataset range a candidate entry is tested against
N_SIGMA = 3.0  # the dataset's mean +- N_SIGMA std, the other range tested
FORCE_PERCENTILES = (50.0, 90.0, 99.0, 100.0)  # %, of the maximum taxel force per row


def dataset_actions(store: EpisodeStore) -> np.ndarray:
    """Executed actions (R, n) rad/s: every row except each episode's final padding row."""
    parts = [td.get(keys.ACTION)[:-1].numpy() for td in store.episodes]
    if not parts or sum(len(p) for p in parts) == 0:
        raise DatasetError(f"dataset {store.root} has no executed actions")
    return np.concatenate(parts).astype(np.float64)


def dataset_max_force(store: EpisodeStore) -> np.ndarray:
    """Maximum taxel force (R,) N of every stored row."""
    return np.concatenate([td.get(keys.TACTILE).numpy().max(-1) for td in store.episodes])


def action_stats(actions: np.ndarray) -> dict:
    """Per-joint distribution of actions (M, n) rad/s (any leading shape is flattened).

    Returns:
        ``{"count", "mean", "std", "p1", "p5", "p50", "p95", "p99", "abs_max"}``; lists of n
        floats (rad/s) except ``count``. ``std`` is the population std (ddof 0).
    """
    a = np.asarray(actions, np.float64).reshape(-1, np.shape(actions)[-1])
    out = {"count": int(a.shape[0]), "mean": a.mean(0).tolist(), "std": a.std(0).tolist()}
    for p, v in zip(PERCENTILES, np.percentile(a, PERCENTILES, axis=0), strict=True):
        out[f"p{p:g}"] = v.tolist()
    out["abs_max"] = np.abs(a).max(0).tolist()
    return out


def outside_fractions(
    reference: np.ndarray,
    candidates: np.ndarray,
    n_sigma: float = N_SIGMA,
    pct: tuple[float, float] = RANGE,
) -> dict:
    """Fraction of candidate entries outside the reference's ranges, per joint and overall.

    Args:
        reference: (M, n) dataset actions, rad/s.
        candidates: (..., n) planner candidate actions, rad/s (e.g. (S, N, H, n)).
        n_sigma: the ``mean +- n_sigma std`` range (per joint).
        pct: the percentile range (per joint), %.

    Returns:
        ``{"sigma": {"per_joint": [n], "all": f}, "range": {...}, "n_sigma", "pct",
        "bounds"}``; an entry is outside when strictly beyond a bound.
    """
    ref = np.asarray(reference, np.float64).reshape(-1, np.shape(reference)[-1])
    c = np.asarray(candidates, np.float64).reshape(-1, ref.shape[1])
    mean, std = ref.mean(0), ref.std(0)
    lo_p, hi_p = np.percentile(ref, pct, axis=0)
    out = {"n_sigma": n_sigma, "pct": list(pct)}
    for name, lo, hi in (
        ("sigma", mean - n_sigma * std, mean + n_sigma * std),
        ("range", lo_p, hi_p),
    ):
        outside = (c < lo) | (c > hi)  # (M', n)
        out[name] = {"per_joint": outside.mean(0).tolist(), "all": float(outside.mean())}
        out.setdefault("bounds", {})[name] = {"lo": lo.tolist(), "hi": hi.tolist()}
    return out


def contact_regimes(max_force: np.ndarray, f_min: float, f_safe: float) -> dict:
    """Contact regimes of rows from their maximum taxel force (R,) N.

    Returns:
        ``{"rows", "f_min_N", "f_safe_N", "frac_above_f_min", "frac_above_f_safe",
        "max_force_pct": {"p50": N, ...}, "max_force_pct_in_contact": {...}}`` (the last over
        rows above ``f_min`` only; None without such rows).
    """
    f = np.asarray(max_force, np.float64).reshape(-1)

    def pct(x: np.ndarray) -> dict:
        vals = np.percentile(x, FORCE_PERCENTILES)
        return {f"p{p:g}": float(v) for p, v in zip(FORCE_PERCENTILES, vals, strict=True)}

    touching = f[f > f_min]
    return {
        "rows": int(f.size),
        "f_min_N": float(f_min),
        "f_safe_N": float(f_safe),
        "frac_above_f_min": float((f > f_min).mean()),
        "frac_above_f_safe": float((f > f_safe).mean()),
        "max_force_pct": pct(f),
        "max_force_pct_in_contact": pct(touching) if touching.size else None,
    }


def planner_candidates(
    env,
    controller,
    states: int,
    seeds: tuple[int, ...] = (0, 1, 2, 3),
    every: int = 4,
    max_episodes: int = 40,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The planner's candidate batches on real planning states of closed-loop episodes.

    Each episode (layout seed ``seeds[i]``, then further seeds ``max(seeds) + 1, ...`` while
    states are missing) is run with ``controller``; every ``every``-th control step, before
    the controller acts, ``controller.mppi.sample(td)`` draws the batch the planner would
    draw there (the same batch the step then plans with: ``MPPIConfig.fixed_samples``).
    Each episode contributes at most ``ceil(states / len(seeds))`` states, so the states
    spread over several layouts.

    Args:
        env: the task's environment (images not needed).
        controller: a ``PlannerModule`` (``reset()``, ``__call__(td)``, ``.mppi``), e.g.
            ``make_controller("tactic-k", task=env.task)``.
        states: planning states S to sample.
        seeds: layout seeds of the first episodes.
        every: control steps between sampled states.
        max_episodes: give up after this many episodes.

    Returns:
        candidates (S, N, H, n) rad/s; max taxel force (S,) N of the sampled states; the
        layout seeds used.
    """
    per_episode = math.ceil(states / len(seeds))
    cands, forces, used = [], [], []
    seed_list = list(seeds)
    while len(cands) < states:
        if len(used) >= max_episodes:
            raise RuntimeError(f"{max_episodes} episodes gave only {len(cands)} of {states} states")
        k = len(used)
        seed = seed_list[k] if k < len(seed_list) else max(seed_list) + 1 + k - len(seed_list)
        used.append(seed)
        torch.manual_seed(seed)  # any torch-sampled noise of the planner is reproducible
        env.set_seed(seed)
        td = env.reset()
        controller.reset()
        taken, t = 0, 0
        while taken < per_episode and len(cands) < states:
            if t % every == 0:
                u, _ = controller.mppi.sample(td)  # (N, H, n)
                cands.append(u.detach().cpu().double().numpy())
                forces.append(float(td.get(keys.TACTILE).max()))
                taken += 1
            controller(td)
            td = env.step(td)["next"]
            t += 1
            if td.get(keys.DONE).item():
                break
    return np.stack(cands), np.asarray(forces), used


def coverage_report(
    store: EpisodeStore,
    candidates: np.ndarray | None,
    planner_force: np.ndarray | None = None,
    f_min: float | None = None,
    f_safe: float | None = None,
) -> dict:
    """The coverage of the planner's candidates (S, N, H, n) by the dataset in ``store``.

    Args:
        store: the dataset.
        candidates: (S, N, H, n) planner candidate actions, rad/s; None for the dataset alone.
        planner_force: (S,) N, max taxel force of the planning states (their contact regime).
        f_min: N, active-contact threshold; default the dataset's (``env_config.f_min``).
        f_safe: N, F_safe; default the dataset's (``control.f_safe_N``).

    Raises:
        DatasetError: when a threshold is neither given nor in the dataset's metadata.
    """
    meta = store.meta
    if f_min is None:
        f_min = meta.get("env_config", {}).get("f_min")
    if f_safe is None:
        f_safe = meta.get("control", {}).get("f_safe_N")
    if f_min is None or f_safe is None:
        raise DatasetError(
            f"dataset {store.root} does not record f_min / F_safe; pass them (--f-min, --f-safe)"
        )
    actions = dataset_actions(store)
    kinds = [e["kind"] for e in store.entries]
    out = {
        "dataset": str(store.root),
        "task": meta.get("task"),
        "episodes": {k: kinds.count(k) for k in sorted(set(kinds))},
        "qd_max": meta.get("robot", {}).get("qd_max"),
        "dataset_actions": action_stats(actions),
        "dataset_contact": contact_regimes(dataset_max_force(store), f_min, f_safe),
    }
    if candidates is not None:
        c = np.asarray(candidates)
        out["planner_candidates"] = {"shape": list(c.shape), **action_stats(c)}
        out["outside"] = outside_fractions(actions, c)
    if planner_force is not None:
        out["planner_contact"] = contact_regimes(planner_force, f_min, f_safe)
    return out


def plot_coverage(
    actions: np.ndarray,
    candidates: np.ndarray,
    path: str | Path,
    qd_max: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """Per-joint histograms of dataset actions (M, n) against planner candidates (..., n).

    Densities (each normalised), the dataset's ``mean +- 3 std`` dashed, ``+- qd_max``
    dotted.
    """
    from tactic.viz import _plt, save_figure

    plt = _plt()
    a = np.asarray(actions).reshape(-1, np.shape(actions)[-1])
    c = np.asarray(candidates).reshape(-1, a.shape[1])
    n = a.shape[1]
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
    lim = float(np.abs(np.concatenate([a, c])).max()) * 1.05 or 1.0
    bins = np.linspace(-lim, lim, 81)
    for j, ax in enumerate(axes.flat):
        if j >= n:
            ax.axis("off")
            continue
        ax.hist(a[:, j], bins=bins, density=True, alpha=0.6, color="tab:blue", label="dataset")
        ax.hist(c[:, j], bins=bins, density=True, alpha=0.5, color="tab:red", label="planner")
        m, s = a[:, j].mean(), a[:, j].std()
        for x in (m - N_SIGMA * s, m + N_SIGMA * s):
            ax.axvline(x, color="tab:blue", ls="--", lw=0.8)
        if qd_max is not None:
            for x in (-qd_max[j], qd_max[j]):
                ax.axvline(x, color="k", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set(title=f"joint {j + 1}", xlabel="rad/s")
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
