"""Worker processes for evaluation episodes that stop with their parent.

:func:`run_pool` runs ``fn(item)`` for each item in ``n`` spawned processes and hands each
result back to the parent as it comes. The pool is made to be interrupted:

- SIGINT or SIGTERM of the parent (inside :func:`stop_on_signals`) raises
  :class:`Interrupted` in the parent, which cancels the queued items and terminates the
  workers before re-raising; no worker outlives the call.
- Workers ignore SIGINT: a Ctrl-C in a terminal reaches the whole process group, and the
  parent alone decides what to stop (no traceback from every worker).
- A worker whose parent is gone (``kill -9`` of the parent) notices within half a second
  and exits, so no orphan keeps computing or writing.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

from tactic.signals import Interrupted, die_with_parent, stop_on_signals

log = logging.getLogger(__name__)

_WATCH_S = 0.5  # s, how often a worker checks that its parent is alive


__all__ = ["Interrupted", "run_pool", "stop_on_signals"]


def _worker(fn, initializer, initargs, tasks, results, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent, _WATCH_S)
    if initializer is not None:
        initializer(*initargs)
    while True:
        item = tasks.get()
        if item is None:
            return
        i, arg = item
        try:
            results.put((i, True, fn(arg)))
        except Exception:
            results.put((i, False, traceback.format_exc()))


def run_pool(
    fn: Callable[[Any], Any],
    items: list,
    workers: int,
    on_result: Callable[[int, Any], None],
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
    join_timeout_s: float = 5.0,
) -> None:
    """Run ``fn(items[i])`` in ``workers`` spawned processes; ``on_result(i, value)`` in order
    of completion.

    ``fn``, ``initializer`` and the items must be picklable (module-level functions).

    Raises:
        RuntimeError: an item failed in a worker (with the worker's traceback) or a worker
            died; the other workers are stopped first.
        Interrupted: from :func:`stop_on_signals` around the call; queued items are
            cancelled and the workers stopped first.
    """
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # MuJoCo's GL contexts and torch threads do not survive fork
    tasks, results = ctx.Queue(), ctx.Queue()
    procs = [
        ctx.Process(
            target=_worker,
            args=(fn, initializer, initargs, tasks, results, os.getpid()),
            name=f"tactic-eval-worker-{k}",
            daemon=True,
        )
        for k in range(min(workers, len(items)))
    ]
    try:
        for p in procs:
            p.start()
        for i, item in enumerate(items):
            tasks.put((i, item))
        for _ in procs:
            tasks.put(None)
        pending = len(items)
        while pending:
            try:
                i, ok, value = results.get(timeout=0.2)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(
                        f"evaluation worker {dead[0].name} died (exit code {dead[0].exitcode})"
                    ) from None
                continue
            if not ok:
                raise RuntimeError(f"item {i} ({items[i]!r}) failed in a worker:\n{value}")
            pending -= 1
            on_result(i, value)
    finally:
        _stop(procs, tasks, results, join_timeout_s)


def _stop(procs, tasks, results, join_timeout_s: float) -> None:
    """Terminate live workers (SIGTERM, then SIGKILL) and release the queues.

    A second Ctrl-C while stopping is held back until the workers are gone (it would
    otherwise abort the cleanup and leave them running).
    """
    held = {signal.SIGINT, signal.SIGTERM}
    blocked = threading.current_thread() is threading.main_thread()
    if blocked:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        _terminate(procs, tasks, results, join_timeout_s)
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _terminate(procs, tasks, results, join_timeout_s: float) -> None:
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + join_timeout_s
    for p in procs:
        if p.pid is None:
            continue
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            log.warning("worker %s did not stop on SIGTERM; killing it", p.name)
            p.kill()
            p.join()
    for q in (tasks, results):
        q.cancel_join_thread()  # do not block on items no worker will read
        q.close()
