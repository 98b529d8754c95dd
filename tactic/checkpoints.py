"""Where checkpoints are found: one function, :func:`resolve_checkpoint`.

The shipped checkpoints sit in the repository's top-level ``checkpoints/`` folder. That folder
is not part of the installed package, so after a non-editable install (or for a lab's own
checkpoint store) the directory is named explicitly. The search order is:

1. an explicit path given by the caller (a file; a directory or a missing file is an error);
2. ``$TACTIC_CHECKPOINTS`` (a directory), if set;
3. the ``checkpoints/`` folder of a source checkout (next to the ``tactic`` package).

Examples:
    >>> from tactic.checkpoints import checkpoint_dirs
    >>> isinstance(checkpoint_dirs(), list)
    True
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "TACTIC_CHECKPOINTS"

# the shipped checkpoint of each role, by file name inside a checkpoint directory
SHIPPED = {
    "world_model": "world_model_cpu.ckpt",
    "world_model_notac": "world_model_notac.ckpt",
    "world_model_notacnomask": "world_model_notacnomask.ckpt",
    "draft": "draft_cpu.ckpt",
    "value": "value_iql.ckpt",
    "self_collision_kinova3": "self_collision_kinova3.pt",
    "k_spr_maze": "k_spr_maze.json",
    "tdmpc2": "tdmpc2_maze.ckpt",
    "dreamerv3": "dreamerv3_maze.ckpt",
}


def checkpoint_dirs() -> list[Path]:
    """The directories searched for shipped checkpoints, in order."""
    dirs = []
    env = os.environ.get(ENV_VAR)
    if env:
        dirs.append(Path(env).expanduser())
    source = Path(__file__).resolve().parents[1] / "checkpoints"
    if source.is_dir():
        dirs.append(source)
    return dirs


def check_file(path: str | Path, what: str = "checkpoint") -> Path:
    """``path`` as a ``Path`` if it is a non-empty file; a clear error naming it otherwise."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise IsADirectoryError(f"{what} {p} is a directory, not a checkpoint file")
    if not p.is_file():
        raise FileNotFoundError(f"{what} {p} not found")
    if p.stat().st_size == 0:
        raise ValueError(f"{what} {p} is empty (0 bytes): a truncated copy or download?")
    return p


def resolve_checkpoint(path: str | Path | None, role: str, required: bool = True) -> Path | None:
    """The checkpoint file to load for ``role`` (a key of :data:`SHIPPED`).

    Args:
        path: an explicit file; takes precedence and must exist.
        role: which shipped checkpoint to look for when ``path`` is None.
        required: when False and ``path`` is None, a missing shipped file gives None.

    Raises:
        FileNotFoundError: with the searched directories and how to provide the file.
    """
    if path is not None:
        return check_file(path, f"{role} checkpoint")
    if role not in SHIPPED:
        raise KeyError(f"unknown checkpoint role {role!r}; known roles: {sorted(SHIPPED)}")
    dirs = checkpoint_dirs()
    for d in dirs:
        p = d / SHIPPED[role]
        if p.is_file():
            return check_file(p, f"{role} checkpoint")
    if not required:
        return None
    searched = ", ".join(str(d) for d in dirs) or "none"
    raise FileNotFoundError(
        f"{role} checkpoint {SHIPPED[role]} not found (searched: {searched}); pass its path, "
        f"set ${ENV_VAR} to a directory holding it, or train it (checkpoints/*.md and "
        f"configs/ give the commands: tactic fit --config ...)"
    )
