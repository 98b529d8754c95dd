"""Micro-benchmark of the contact-aware sampler: noise, shaping and the safety QP.

Used by ``tactic bench planner``; returns plain dicts so the CLI can print or save them.

Examples:
    >>> result = bench_shaping(n_contacts=(2,), repeats=3, large=None)
    >>> sorted(result["rows"][0])  # doctest: +NORMALIZE_WHITESPACE
    ['horizon', 'modified_frac', 'n_contacts', 'n_dof', 'n_particles', 'noise_fixed_ms',
     'noise_ms', 'qp_ms', 'shaping_ms', 'total_ms']
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from functools import partial

import torch

from tactic.planners.sampling import HaltonSplineNoise, NoiseConfig
from tactic.planners.shaping import ShapingConfig, safety_projection, shape_perturbations

__all__ = ["bench_shaping"]

_N_TAXELS = 22  # taxel rows in Jn, as on the Gen3 skin


def _median_ms(fn: Callable[[], object], repeats: int, device: torch.device) -> float:
    """Median wall time of ``fn`` in milliseconds (3 warm-up calls, CUDA-synchronised)."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for _ in range(3):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench_shaping(
    n_particles: int = 100,
    horizon: int = 8,
    n_dof: int = 7,
    n_contacts: Sequence[int] = (0, 2, 4),
    repeats: int = 50,
    *,
    large: tuple[int, int] | None = (1000, 30),
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
    seed: int = 0,
) -> dict:
    """Median milliseconds of noise sampling, shaping and the safety QP.

    Each size ``(N, H)`` (the given one, then ``large`` if not None) is timed for every
    contact count ``K``: ``K`` of 22 taxels press with 20 N (active and above ``F_safe``, so all
    ``K`` rows enter both the projectors and the QP); the nominal mean points into the
    contacts so that a sizeable share of samples violates the constraints.

    Returns:
        ``{"device", "dtype", "threads", "rows"}`` where each row holds ``n_particles``,
        ``horizon``, ``n_dof``, ``n_contacts``, ``noise_ms`` (fresh Halton draw),
        ``noise_fixed_ms`` (STORM's fixed sample set), ``shaping_ms`` (projectors + S + apply),
        ``qp_ms`` (safety projection only), ``total_ms`` (:func:`shape_perturbations`) and
        ``modified_frac`` (share of samples the QP changed).
    """
    device = torch.device(device)
    gen = torch.Generator().manual_seed(seed)
    sizes = [(n_particles, horizon)] + ([large] if large is not None else [])
    no_qp, full = ShapingConfig(use_qp=False), ShapingConfig()
    rows = []
    for n, h in sizes:
        fresh = HaltonSplineNoise(NoiseConfig(n, h, n_dof, seed=seed, fixed_samples=False))
        fixed = HaltonSplineNoise(NoiseConfig(n, h, n_dof, seed=seed, fixed_samples=True))
        scale = torch.full((n_dof,), 1.0, device=device, dtype=dtype)
        noise_ms = _median_ms(partial(fresh.sample, scale), repeats, device)
        noise_fixed_ms = _median_ms(partial(fixed.sample, scale), repeats, device)
        delta = fresh.sample(scale * 10.0)  # (N, H, n), rad/s
        for k in n_contacts:
            jn = torch.randn(_N_TAXELS, n_dof, generator=gen).to(device, dtype)  # (22, n)
            forces = torch.zeros(_N_TAXELS, device=device, dtype=dtype)
            forces[:k] = 20.0
            mu = -0.3 * jn[:k].sum(0).expand(h, n_dof) if k else torch.zeros(h, n_dof)
            mu = mu.to(device, dtype)  # (H, n), pushes into the contacts
            shaped = shape_perturbations(delta, mu, jn, forces, no_qp).delta
            viol = jn[:k]
            rows.append(
                {
                    "n_particles": n,
                    "horizon": h,
                    "n_dof": n_dof,
                    "n_contacts": k,
                    "noise_ms": noise_ms,
                    "noise_fixed_ms": noise_fixed_ms,
                    "shaping_ms": _median_ms(
                        partial(shape_perturbations, delta, mu, jn, forces, no_qp), repeats, device
                    ),
                    "qp_ms": _median_ms(
                        partial(safety_projection, shaped, mu, viol), repeats, device
                    ),
                    "total_ms": _median_ms(
                        partial(shape_perturbations, delta, mu, jn, forces, full), repeats, device
                    ),
                    "modified_frac": float(safety_projection(shaped, mu, viol)[1].float().mean()),
                }
            )
    return {
        "device": str(device),
        "dtype": str(dtype),
        "threads": torch.get_num_threads(),
        "rows": rows,
    }
