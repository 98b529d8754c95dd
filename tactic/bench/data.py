"""Throughput of data collection and of the training loader (dicts, JSON-able).

python -c "from tactic.bench.data import bench_collect; print(bench_collect())"
python -c "from tactic.bench.data import bench_loader; print(bench_loader('data/maze_small'))"
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from tactic.bench.timing import median_ms


def bench_collect(
    image_size: int = 64, seconds: float = 5.0, kind: str = "random", seed: int = 0
) -> dict:
    """Frames per second of one collection worker, rendering at ``image_size``.

    Collects one episode of ``kind`` (``random``: exactly ``seconds`` long unless it reaches
    the goal) in this process, through the whole pipeline: plan, simulate, replay with
    rendering, write. Torch uses one thread, as in a worker.

    Returns:
        ``frames_per_s`` (stored rows / wall time), the per-frame breakdown in ms
        (``sim_ms`` closed loop without images, ``record_ms`` replay with rendering,
        ``write_ms``), ``plan_s``, ``frames``, ``image_size``.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from tactic.data.collect import Collector
    from tactic.data.presets import preset

    torch.set_num_threads(1)
    cfg = preset("ci", n_expert=1, n_random=1, image_size=image_size, seed=seed,
                 random_seconds=seconds, expert_seconds=max(seconds, 10.0))  # fmt: skip
    col = Collector(cfg)
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        t = median_ms(lambda: col.run(Path(tmp), kind, 0), 1, warmup=0, after=runs.append)
    col.close()
    info, wall = runs[0], t["median_ms"] / 1e3
    n, t = info["rows"], info["timing"]
    return {
        "kind": kind,
        "image_size": image_size,
        "frames": n,
        "seconds": wall,
        "frames_per_s": n / wall,
        "sim_ms": 1e3 * t["sim_s"] / n,
        "record_ms": 1e3 * t["record_s"] / n,
        "write_ms": 1e3 * t["write_s"] / n,
        "plan_s": t["plan_s"],
    }


def bench_loader(
    root: str | Path | None = None,
    batch_size: int = 32,
    batches: int = 30,
    num_workers: int = 0,
    images: bool = True,
    image_size: int = 64,
) -> dict:
    """Windows per second served by :class:`EpisodeDataModule`'s training loader.

    Args:
        root: a dataset; None writes a synthetic one (8 episodes of 300 rows) to a temp dir.
        batch_size: windows per batch (paper: 32).
        batches: timed batches (after one warm-up batch).
        num_workers: DataLoader worker processes.
        images: serve the image keys.
        image_size: px, of the synthetic dataset.

    Returns:
        ``windows_per_s``, ``batches_per_s``, ``ms_per_batch``, ``batch_mb`` (bytes of one
        batch), the settings.
    """
    from tactic.data.datamodule import EpisodeDataModule
    from tactic.testing.data import make_synthetic_dataset

    tmp = None
    if root is None:
        tmp = tempfile.TemporaryDirectory()
        root = make_synthetic_dataset(Path(tmp.name) / "syn", rows=[300] * 8,
                                      image_size=image_size)  # fmt: skip
    try:
        dm = EpisodeDataModule(str(root), batch_size=batch_size, num_workers=num_workers,
                               images=images)  # fmt: skip
        it = iter(dm.train_dataloader())
        first = next(it)
        nbytes = sum(v.numel() * v.element_size() for v in first.values(True, True))
        served: list[int] = []  # windows of each timed batch (0 once the epoch ran out)

        def fetch() -> int:
            b = next(it, None)
            return 0 if b is None else b.batch_size[0]

        times: list[float] = []
        median_ms(fetch, batches, warmup=0, after=served.append, samples=times)
        n = sum(served)
        if n == 0:
            raise ValueError(f"the loader served only one batch of {root}: use a larger dataset")
        # a call that found the epoch exhausted served nothing: time only the batches
        dt = sum(t for t, k in zip(times, served, strict=True) if k) / 1e3
    finally:
        if tmp is not None:
            tmp.cleanup()
    return {
        "root": str(root) if tmp is None else "synthetic",
        "batch_size": batch_size,
        "num_workers": num_workers,
        "images": images,
        "window": dm.window,
        "windows": n,
        "windows_per_s": n / dt,
        "batches_per_s": n / batch_size / dt,
        "ms_per_batch": 1e3 * dt / max(1, n / batch_size),
        "batch_mb": nbytes / 2**20,
    }
