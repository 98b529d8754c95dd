"""The Ray backend of ``tactic eval`` and ``tactic collect``: one item = one Ray task.

:func:`run_ray` is the Ray counterpart of the local worker pools
(:func:`tactic.eval.pool.run_pool`, :func:`tactic.data.workers.run_pool`): it submits
``fn(item)`` for every item as a Ray task with its own CPU / GPU request and hands each
result back in this (driver) process as it finishes (``ray.wait``). The tasks only compute;
the driver writes every file, so a Ray run fills the same resumable on-disk layout as a local
run, and the cluster's nodes need no shared file system for the results.

Where Ray runs:

- ``address=None`` and no Ray instance in this process: a local instance is started (all
  cores, or ``local_cpus``) and shut down at the end;
- ``address="auto"`` (a cluster started with ``ray start --head`` on this machine) or
  ``"ray://host:10001"`` (Ray Client): the run is one job on that cluster;
- Ray already initialised in this process (``ray.init`` by the caller, e.g. a test): that
  instance is used and left running.

Stopping: SIGINT or SIGTERM (inside :func:`tactic.signals.stop_on_signals`) raises
:class:`~tactic.signals.Interrupted` in the driver, which cancels every unfinished task
(``ray.cancel(force=True)`` kills the worker running it) and shuts a local instance down
before re-raising; a task that fails cancels the others the same way.

Examples:
    >>> cfg = RayConfig(cpus=2)
    >>> cfg.task_options()
    {'num_cpus': 2.0, 'num_gpus': 0.0, 'max_retries': 0}
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

_WAIT_S = 0.5  # s, how long one ray.wait blocks before signals are looked at again
# forwarded to every Ray worker: where the shipped checkpoints are, the rendering backend
_FORWARDED_ENV = ("TACTIC_CHECKPOINTS", "MUJOCO_GL")

INSTALL_HINT = "pip install 'tactic[ray]'"


@dataclass(frozen=True)
class RayConfig:
    """Where the tasks run and what each one asks for.

    Args:
        address: ``None`` starts a local instance; ``"auto"`` joins the cluster running on
            this machine (``ray start --head``); ``"ray://host:10001"`` a remote one.
        cpus: CPUs per task (one episode); also its torch threads.
        gpus: GPUs per task (fractions share a GPU).
        local_cpus: CPUs of a local instance started here (None: every core); ignored with
            an ``address``.
    """

    address: str | None = None
    cpus: float = 1.0
    gpus: float = 0.0
    local_cpus: int | None = None

    def __post_init__(self) -> None:
        if self.cpus <= 0 or self.gpus < 0:
            raise ValueError(f"--ray-cpus must be > 0 and --ray-gpus >= 0, got {self.cpus}, "
                             f"{self.gpus}")  # fmt: skip
        if self.local_cpus is not None and self.local_cpus < 1:
            raise ValueError(f"a local Ray instance needs >= 1 CPU, got {self.local_cpus}")

    def task_options(self) -> dict:
        """``ray.remote(...).options`` of every task: its resources, and no retries (a
        failed episode is an error, as in the local pools)."""
        return {"num_cpus": float(self.cpus), "num_gpus": float(self.gpus), "max_retries": 0}

    @property
    def threads(self) -> int:
        """torch threads of a task: its whole CPUs (at least one)."""
        return max(1, int(self.cpus))


def import_ray():
    """``ray``, imported on first use.

    Raises:
        ImportError: Ray is not installed (saying what to install), or a package Ray loads
            for its object serialisation (pyarrow) does not import beside this NumPy.
    """
    try:
        import ray
    except ModuleNotFoundError as e:
        raise ImportError(
            f"--backend ray needs Ray, which is not installed: {INSTALL_HINT}"
        ) from e
    try:  # Ray imports pyarrow, when installed, in the first task it submits
        import pyarrow  # noqa: F401
    except ModuleNotFoundError:
        pass  # not installed: Ray does without it
    except ImportError as e:
        import numpy

        raise ImportError(
            f"Ray loads pyarrow for its serialisation, and the installed pyarrow does not "
            f"import beside NumPy {numpy.__version__} ({e}); install a pyarrow built for "
            f"this NumPy (e.g. pip install 'pyarrow<22' for NumPy 1.x) or uninstall pyarrow"
        ) from e
    return ray


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    """The body of every Ray task."""
    return fn(item)


def _env_vars() -> dict[str, str]:
    return {k: os.environ[k] for k in _FORWARDED_ENV if k in os.environ}


def _connect(ray, config: RayConfig) -> bool:
    """Initialise Ray unless this process already did; True if a local instance was started
    here (to shut down at the end)."""
    if ray.is_initialized():
        return False
    local = config.address is None
    ray.init(
        address=config.address,
        num_cpus=config.local_cpus if local else None,
        include_dashboard=False,
        logging_level=logging.WARNING,
        runtime_env={"env_vars": _env_vars()},
    )
    res = ray.cluster_resources()
    log.info("Ray %s: %g CPUs, %g GPUs", "local instance" if local else config.address,
             res.get("CPU", 0), res.get("GPU", 0))  # fmt: skip
    if res.get("CPU", 0) < config.cpus or res.get("GPU", 0) < config.gpus:
        log.warning(
            "the Ray cluster has %g CPUs and %g GPUs; a task asks for %g and %g, so tasks "
            "wait until nodes with them join", res.get("CPU", 0), res.get("GPU", 0),
            config.cpus, config.gpus,
        )  # fmt: skip
    return local


def run_ray(
    fn: Callable[[Any], Any],
    items: list,
    on_result: Callable[[int, Any], None],
    config: RayConfig | None = None,
) -> None:
    """Run ``fn(items[i])`` as one Ray task each; ``on_result(i, value)`` here, in order of
    completion.

    ``fn`` must be importable by the workers (a module-level function of an installed
    package) and the items and results serialisable.

    Raises:
        RuntimeError: an item failed in its task (with the task's traceback), or its worker
            died; the other tasks are cancelled first.
        Interrupted: from :func:`~tactic.signals.stop_on_signals` around the call; the
            unfinished tasks are cancelled and a local instance shut down first.
        ImportError: Ray is missing (:func:`import_ray`).
    """
    config = config or RayConfig()
    ray = import_ray()
    if not items:
        return
    started = _connect(ray, config)
    pending: dict = {}
    try:
        task = ray.remote(_call).options(**config.task_options())
        fn_ref = ray.put(fn)  # shipped once, not with every task
        pending = {task.remote(fn_ref, item): i for i, item in enumerate(items)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=_WAIT_S)
            for ref in done:
                i = pending.pop(ref)
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayError as e:
                    msg = f"item {i} ({items[i]!r}) failed in a Ray task:\n{e}"
                    raise RuntimeError(msg) from None
                on_result(i, value)
    finally:
        _stop(ray, list(pending), started)


def _stop(ray, refs: list, shutdown: bool) -> None:
    """Cancel ``refs`` and shut a local instance down, with SIGINT / SIGTERM held back (a
    second Ctrl-C would otherwise abort the cleanup and leave workers running)."""
    held = {signal.SIGINT, signal.SIGTERM}
    blocked = threading.current_thread() is threading.main_thread()
    if blocked:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        for ref in refs:
            ray.cancel(ref, force=True)
        if refs:
            log.warning("cancelled %d unfinished Ray tasks", len(refs))
        if shutdown:
            ray.shutdown()
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
