"""The worker pool of ``tactic collect --workers N``: spawned processes, one Collector each.

Workers never outlive the collection that started them:

- SIGINT or SIGTERM of the parent raises :class:`Interrupted` in it (:func:`stop_on_signals`);
  leaving the pool's context terminates the workers, and the parent logs what finished
  before it exits;
- ``kill -9`` of the parent cannot be caught: on Linux each worker asks the kernel to kill it
  when its parent dies (:func:`die_with_parent`), and on every platform each worker holds the
  dataset's writers lock (:func:`tactic.data.storage.hold_writer_lock`), so the next
  collection waits for live orphans instead of racing them for the same episode.

An interrupted episode leaves only a temporary directory, which the next run removes.

``tactic collect --backend ray`` runs :func:`ray_episode` as one Ray task per episode
(:mod:`tactic.ray_pool`) instead: those tasks only collect, and the collecting process
writes each episode, under its own lock.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterator
from pathlib import Path

from tactic.data.storage import hold_writer_lock
from tactic.signals import Interrupted, die_with_parent, stop_on_signals

__all__ = ["Interrupted", "die_with_parent", "init_worker", "ray_episode", "run_job",
           "run_pool", "stop_on_signals"]  # fmt: skip


_WORKER = None  # the Collector of this worker process


def init_worker(cfg, controller: Callable | None, root: str, parent: int) -> None:
    """Pool initializer: tie the worker to its parent, mark it a writer, build its Collector.

    Args:
        cfg: the :class:`~tactic.data.presets.CollectConfig`.
        controller: factory ``controller(env)`` of the expert driver's controller, or None.
        root: dataset directory.
        parent: pid of the collecting process.
    """
    global _WORKER
    die_with_parent(parent)
    # the parent handles Ctrl-C (the whole process group receives it) and stops the pool
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    hold_writer_lock(root)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from tactic.data.collect import Collector

    torch.set_num_threads(1)
    _WORKER = Collector(cfg, controller=controller)


def run_job(job: tuple[str, str, int]) -> dict:
    """Collect one episode slot ``(root, kind, index)`` in this worker."""
    root, kind, index = job
    return _WORKER.run(Path(root), kind, index)


# per Ray worker process: the Collector of the last (configuration, controller) it served
_RAY_WORKER: tuple[bytes, object] | None = None


def ray_episode(item: tuple) -> tuple[dict, object, dict]:
    """The Ray task of one episode slot ``(cfg, controller, kind, index)``: collect it
    without writing (:meth:`~tactic.data.collect.Collector.episode`); the driver stores it.

    The worker's Collector is built on its first task and reused while the configuration
    and the controller factory stay the same (Ray reuses worker processes).
    """
    global _RAY_WORKER
    import pickle

    cfg, controller, kind, index = item
    key = pickle.dumps((cfg, controller))
    if _RAY_WORKER is None or _RAY_WORKER[0] != key:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported here
        import torch

        from tactic.data.collect import Collector

        if _RAY_WORKER is not None:
            _RAY_WORKER[1].close()
        torch.set_num_threads(1)
        _RAY_WORKER = (key, Collector(cfg, controller=controller))
    return _RAY_WORKER[1].episode(kind, index)


def run_pool(
    cfg,
    jobs: list[tuple[str, str, int]],
    workers: int,
    controller: Callable | None,
    root: str | Path,
) -> Iterator[dict]:
    """Run ``jobs`` on ``workers`` spawned processes; yields each episode's info as it ends.

    Closing the generator early, or an exception in the consumer (e.g. :class:`Interrupted`),
    terminates the workers.
    """
    ctx = mp.get_context("spawn")
    initargs = (cfg, controller, str(root), os.getpid())
    with ctx.Pool(min(workers, len(jobs)), initializer=init_worker, initargs=initargs) as pool:
        yield from pool.imap_unordered(run_job, jobs)
