"""The timer of every benchmark (:func:`median_ms`) and the stamp of library code."""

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


def median_ms(fn: Callable[[], object], repeats: int = 50, warmup: int = 5, sync=None) -> dict:
    """Median and 90th percentile wall time of ``fn()`` in ms (``sync``: e.g. CUDA sync)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if sync:
            sync()
        t = time.perf_counter()
        fn()
        if sync:
            sync()
        times.append((time.perf_counter() - t) * 1e3)
    return {"median_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90))}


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
    with torch.profiler.record_function(name):
        t = time.perf_counter()
        try:
            yield
        finally:
            stats[key] = stats.get(key, 0.0) + (time.perf_counter() - t) * 1e3
