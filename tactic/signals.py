"""Stopping long runs cleanly: signals in the parent, no orphans among its workers.

Used by the worker pools of ``tactic collect`` (:mod:`tactic.data.workers`) and ``tactic
eval`` (:mod:`tactic.eval.pool`):

- :func:`stop_on_signals` turns SIGINT / SIGTERM of the parent into :class:`Interrupted`, so
  the pool's code can cancel queued work, stop its workers and report what finished;
- :func:`die_with_parent`, called in each worker, ends the worker when its parent is gone
  (``kill -9`` of the parent cannot be caught there): at once through the kernel on Linux
  (``PR_SET_PDEATHSIG``), and within ``watch_s`` seconds through a watcher thread elsewhere.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator

_PR_SET_PDEATHSIG = 1  # prctl option, linux/prctl.h


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal; ``signum`` says which. ``str()`` is its name.

    A ``KeyboardInterrupt``, so an ``except Exception`` on the way up cannot swallow it.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(self.signum).name)

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal: 128 + signum."""
        return 128 + self.signum


@contextlib.contextmanager
def stop_on_signals(signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Raise :class:`Interrupted` in this (main) thread on any of ``signals`` in the block.

    Outside the main thread signal handlers cannot be set; the block then runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Interrupted(signum)

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def die_with_parent(parent: int, watch_s: float = 0.5) -> None:
    """End this (worker) process when its parent ``parent`` (pid) is gone.

    Exits at once if the parent is already gone. On Linux the kernel sends SIGKILL when the
    parent dies; on every platform a daemon thread also checks every ``watch_s`` seconds.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(watch_s)
        os._exit(1)  # orphaned: the parent was killed without stopping us

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
