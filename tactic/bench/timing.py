"""The one timer of every benchmark (:func:`median_ms`) and the stamp of library code."""

from __future__ import annotations

import contextlib
import os
import platform
import time
from collections.abc import Callable, Iterator

import numpy as np
import torch


def machine() -> dict:
    """What the figures were measured on."""
    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def median_ms(
    fn: Callable[[], object],
    repeats: int = 50,
    warmup: int = 5,
    sync: Callable[[], object] | None = None,
    *,
    setup: Callable[[], object] | None = None,
    after: Callable[[object], object] | None = None,
    samples: list[float] | None = None,
) -> dict:
    """Median and 90th percentile wall time of ``fn()`` in ms.

    Args:
        fn: the timed call.
        repeats: timed calls.
        warmup: untimed calls first (caches, lazy initialisation, allocator).
        sync: called before and after each timed call (e.g. ``torch.cuda.synchronize``).
        setup: called, untimed, before every call (warm-up included): e.g. the next action
            of an environment loop.
        after: called, untimed, with the result of every call: e.g. collecting a planner's
            own stage timings, or resetting a finished episode.
        samples: if given, each timed call's ms are appended to it (means, sums).

    Returns:
        ``{"median_ms", "p90_ms"}``.

    Examples:
        >>> times = []
        >>> r = median_ms(lambda: sum(range(100)), repeats=4, warmup=1, samples=times)
        >>> sorted(r), len(times)
        (['median_ms', 'p90_ms'], 4)
    """
    for _ in range(warmup):
        if setup:
            setup()
        res = fn()
        if after:
            after(res)
    times = []
    for _ in range(repeats):
        if setup:
            setup()
        if sync:
            sync()
        t = time.perf_counter()
        res = fn()
        if sync:
            sync()
        times.append((time.perf_counter() - t) * 1e3)
        if after:
            after(res)
    if samples is not None:
        samples.extend(times)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90))}


def device_sync(device: str | torch.device) -> Callable[[], None] | None:
    """The ``sync`` argument of :func:`median_ms` for ``device`` (None on the CPU)."""
    return torch.cuda.synchronize if str(device).startswith("cuda") else None


@contextlib.contextmanager
def timed(stats: dict[str, float], name: str) -> Iterator[None]:
    """Add the wall time of the block to ``stats[name + "_ms"]`` (ms) and mark it for the profiler.

    Examples:
        >>> stats = {}
        >>> with timed(stats, "sample"):
        ...     _ = sum(range(10))
        >>> sorted(stats)
        ['sample_ms']
    """
    key = f"{name}_ms"
    # the profiler range costs ~20 us even with no profiler running: only open it under one
    scope = (
        torch.profiler.record_function(name)
        if torch._C._autograd._profiler_enabled()
        else contextlib.nullcontext()
    )
    with scope:
        t = time.perf_counter()
        try:
            yield
        finally:
            stats[key] = stats.get(key, 0.0) + (time.perf_counter() - t) * 1e3
