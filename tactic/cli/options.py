"""Options shared by the verbs: checkpoint files, checked numbers, one-line errors.

The checkpoint options are defined once here and taken by every verb that builds a
controller (``tactic eval``, ``tactic demo``, ``tactic bench controller``):

    --world-model FILE   world-model checkpoint (learned variants)
    --draft FILE         draft-model checkpoint (two-fidelity planning)
    --value FILE         IQL value checkpoint (terminal value)
    --self-collision FILE  self-collision classifier (c_coll)
    --diffusion-policy FILE  Diffusion Policy checkpoint (the diffusion-policy baseline)
    --checkpoints DIR    where the shipped-name checkpoints are looked up first
                         (as $TACTIC_CHECKPOINTS; see tactic.checkpoints)

and the backend options of the verbs that run episodes (``tactic eval``, ``tactic collect``):

    --backend {local,ray}   worker processes on this machine (default) or Ray tasks
    --ray-address ADDR      None: a local Ray instance; auto / ray://host:10001: a cluster
    --ray-cpus N, --ray-gpus N   resources of each episode's task

Examples:
    >>> p = VerbParser(prog="tactic x")
    >>> add_checkpoint_options(p)
    >>> ns = p.parse_args(["--draft", "d.ckpt"])
    >>> checkpoint_argv(ns)
    ['--draft', 'd.ckpt']
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

# make_controller keyword -> (option, help)
CHECKPOINT_OPTIONS = {
    "world_model": ("--world-model", "world-model checkpoint (learned variants)"),
    "draft": ("--draft", "draft-model checkpoint (two-fidelity planning)"),
    "value": ("--value", "IQL value checkpoint (terminal value)"),
    "self_collision": ("--self-collision", "self-collision classifier (the c_coll cost)"),
    "tdmpc2": ("--tdmpc2", "TD-MPC2 baseline checkpoint (the tdmpc2 controller)"),
    "diffusion_policy": ("--diffusion-policy", "Diffusion Policy checkpoint (diffusion-policy)"),
    "dreamerv3": ("--dreamerv3", "DreamerV3 baseline checkpoint (the dreamerv3 controller)"),
}


class VerbParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr, with exit status 2."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def _int_at_least(low: int, what: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be {what} (>= {low}), got {value}")
        return value

    parse.__name__ = "integer"  # argparse names the type in its messages
    return parse


positive_int = _int_at_least(1, "positive")
nonnegative_int = _int_at_least(0, "non-negative")


def add_checkpoint_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--world-model``, ``--draft``, ``--value``, ``--self-collision``,
    ``--diffusion-policy`` and ``--checkpoints`` to ``parser`` (one group)."""
    g = parser.add_argument_group(
        "checkpoints",
        "files the controllers load; by default the shipped ones, looked up in --checkpoints, "
        "then $TACTIC_CHECKPOINTS, then the source checkout's checkpoints/",
    )
    for option, help_text in CHECKPOINT_OPTIONS.values():
        g.add_argument(option, metavar="FILE", default=None, help=help_text)
    g.add_argument(
        "--checkpoints",
        metavar="DIR",
        default=None,
        help="directory holding checkpoints under their shipped names (sets $TACTIC_CHECKPOINTS)",
    )


def checkpoint_kwargs(ns: argparse.Namespace) -> dict[str, str]:
    """The checkpoint files named in ``ns``, as ``make_controller`` keywords.

    Raises:
        FileNotFoundError, IsADirectoryError, ValueError: a named file is missing, a
            directory or empty (the message names the option and the file), or
            ``--checkpoints`` is not a directory.
    """
    from tactic.checkpoints import check_file

    if ns.checkpoints is not None and not Path(ns.checkpoints).expanduser().is_dir():
        raise NotADirectoryError(f"--checkpoints {ns.checkpoints} is not a directory")
    out = {}
    for key, (option, _) in CHECKPOINT_OPTIONS.items():
        value = getattr(ns, key)
        if value is not None:
            out[key] = str(check_file(value, f"{option} checkpoint"))
    return out


def checkpoint_argv(ns: argparse.Namespace) -> list[str]:
    """The checkpoint options of ``ns`` as arguments for another verb."""
    argv = []
    for key, (option, _) in CHECKPOINT_OPTIONS.items():
        if getattr(ns, key) is not None:
            argv += [option, str(getattr(ns, key))]
    if ns.checkpoints is not None:
        argv += ["--checkpoints", str(ns.checkpoints)]
    return argv


@contextlib.contextmanager
def checkpoint_dir(path: str | Path | None) -> Iterator[None]:
    """Set ``$TACTIC_CHECKPOINTS`` to ``path`` for the block (worker processes inherit it)."""
    from tactic.checkpoints import ENV_VAR

    if path is None:
        yield
        return
    old = os.environ.get(ENV_VAR)
    os.environ[ENV_VAR] = str(Path(path).expanduser().resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(ENV_VAR, None)
        else:
            os.environ[ENV_VAR] = old


BACKENDS = ("local", "ray")


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend``, ``--ray-address``, ``--ray-cpus`` and ``--ray-gpus`` (one group)."""
    g = parser.add_argument_group(
        "backend",
        "where episodes run: worker processes on this machine (--workers), or one Ray task "
        "per episode on a local Ray instance or a cluster (pip install 'tactic[ray]')",
    )
    g.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: --workers processes here (default); ray: one Ray task per "
                   "episode, results written here as they finish")  # fmt: skip
    g.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="Ray cluster: auto (started with `ray start --head` on this machine) "
                   "or ray://HOST:10001; default: start a local instance (capped at --workers "
                   "tasks at a time when --workers is given)")  # fmt: skip
    g.add_argument("--ray-cpus", type=float, default=1.0, metavar="N",
                   help="CPUs per episode task (also its torch threads; default 1)")  # fmt: skip
    g.add_argument("--ray-gpus", type=float, default=0.0, metavar="N",
                   help="GPUs per episode task (fractions share a GPU; default 0)")  # fmt: skip


def ray_config(ns: argparse.Namespace, workers_given: bool):
    """The :class:`~tactic.ray_pool.RayConfig` of ``ns`` (None with ``--backend local``).

    With a local instance, ``--workers N`` (when given, ``workers_given``) caps it at N tasks
    at a time (N x ``--ray-cpus`` CPUs); with ``--ray-address`` the cluster decides.

    Raises:
        ValueError: the Ray options without ``--backend ray``, ``--workers`` with
            ``--ray-address``, or resources out of range.
        ImportError: Ray is not installed (saying what to install).
    """
    import math

    ray_set = [o for o, v, d in (("--ray-address", ns.ray_address, None),
                                 ("--ray-cpus", ns.ray_cpus, 1.0),
                                 ("--ray-gpus", ns.ray_gpus, 0.0)) if v != d]  # fmt: skip
    if ns.backend != "ray":
        if ray_set:
            raise ValueError(f"{', '.join(ray_set)} given without --backend ray")
        return None
    if ns.ray_address is not None and workers_given:
        raise ValueError("--workers sets the processes of the local backend or of a local Ray "
                         "instance; with --ray-address the cluster's resources decide")  # fmt: skip
    from tactic.ray_pool import RayConfig, import_ray

    import_ray()  # fail now, before any episode, with what to install
    local = None
    if ns.ray_address is None and workers_given:
        local = max(1, math.ceil(ns.workers * ns.ray_cpus))
    return RayConfig(address=ns.ray_address, cpus=ns.ray_cpus, gpus=ns.ray_gpus,
                     local_cpus=local)  # fmt: skip
