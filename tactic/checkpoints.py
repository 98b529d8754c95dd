"""Where checkpoints are found: one function, :func:`resolve_checkpoint`.

The shipped checkpoints sit in the repository's top-level ``checkpoints/`` folder and travel
with the installed package as package data (``tactic/shipped``, a link to that folder in the
checkout; ~22 MB in the wheel), so ``pip install .`` (editable or not) finds them. A lab's own
checkpoint store is named with ``$TACTIC_CHECKPOINTS`` or ``--checkpoints DIR``. The search
order is:

1. an explicit path given by the caller (a file; a directory or a missing file is an error);
2. ``$TACTIC_CHECKPOINTS`` (a directory), if set (``--checkpoints DIR`` sets it);
3. the package's own ``tactic/shipped/`` (the installed copy, or the checkout's link);
4. the ``checkpoints/`` folder of a source checkout (next to the ``tactic`` package), if it is
   not the same folder as 3.

A task's learned models live in a subfolder named by its :class:`~tactic.envs.task.TaskSpec`
(``checkpoints="maze"`` for the redesigned Maze; the original ``maze-v0``'s are at the top
level). With such a ``group``, the task-specific roles (:data:`TASK_ROLES`: world models,
draft, value, the learned baselines) are looked up in ``<dir>/<group>/`` only, so a model
trained on another task is never picked up by accident; the other roles (the robot's
self-collision net, ...) fall back to the top level. A few top-level files predate the
subfolders and were trained on a task that has one (:data:`TOP_LEVEL_GROUP`): they are found
for that task's group (after its subfolder) and refused, with the reason, for every other
task, ``maze-v0`` (the top level's own task) included.

Examples:
    >>> from tactic.checkpoints import checkpoint_dirs
    >>> isinstance(checkpoint_dirs(), list)
    True
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "TACTIC_CHECKPOINTS"
PACKAGE_DIR = "shipped"  # tactic/shipped: the checkpoints as package data

# the shipped checkpoint of each role, by file name inside a checkpoint directory
SHIPPED = {
    "world_model": "world_model_cpu.ckpt",
    "world_model_notac": "world_model_notac.ckpt",
    "world_model_notacnomask": "world_model_notacnomask.ckpt",
    "draft": "draft_cpu.ckpt",
    "value": "value_iql.ckpt",
    "value_notac": "value_iql_notac.ckpt",
    "value_notacnomask": "value_iql_notacnomask.ckpt",
    "self_collision_kinova3": "self_collision_kinova3.pt",
    "self_collision_panda": "self_collision_panda.pt",
    "k_spr_maze": "k_spr_maze.json",
    "tdmpc2": "tdmpc2_maze.ckpt",
    "diffusion_policy": "diffusion_policy_maze.ckpt",
    "dreamerv3": "dreamerv3_maze.ckpt",
    "vjepa_ac": "vjepa_ac_cpu.ckpt",  # V-JEPA 2-AC-style predictor (tactic.models.vjepa_ac)
    "dino_wm": "dino_wm_cpu.ckpt",  # DINO-WM-style predictor, Granular (tactic.models.dino_wm)
}


# roles whose file is not shipped (too large for the package): train them (docs/baselines.md)
# (vjepa_ac: not trained yet; it is trained on the reach task's data, configs/reach/)
# (dino_wm: not trained yet; configs/granular/dino_wm_cpu.yaml on the granular task's data)
NOT_SHIPPED = frozenset({"tdmpc2", "dreamerv3", "vjepa_ac", "dino_wm"})

# roles trained on one task's data: with a task group they are searched in its subfolder only
TASK_ROLES = frozenset(
    {
        "world_model",
        "world_model_notac",
        "world_model_notacnomask",
        "draft",
        "value",
        "value_notac",
        "value_notacnomask",
        "vjepa_ac",
        "dino_wm",
        "tdmpc2",
        "dreamerv3",
        "diffusion_policy",
    }
)

# top-level files of task roles trained on the data of a task whose models now live in a
# subfolder: role -> (that group, what trained it). The top-level diffusion_policy_maze.ckpt
# was trained on data/maze_v1_40, 40 episodes of the redesigned Maze (task `maze`, 168-pad
# `sim` skin; checkpoints/diffusion_policy_maze.md), not on the original Maze of the top level
TOP_LEVEL_GROUP: dict[str, tuple[str, str]] = {
    "diffusion_policy": ("maze", "the 20 expert episodes of data/maze_v1_40 (task maze)"),
}

# how to train the baselines' checkpoints at the paper-preset data's scale (docs/baselines.md)
BASELINE_SCRIPT = "scripts/train_baselines_v1.sh"
BASELINE_ROLES = frozenset({"tdmpc2", "dreamerv3", "diffusion_policy"})


def checkpoint_dirs(group: str | None = None, role: str | None = None) -> list[Path]:
    """The directories searched for shipped checkpoints, in order.

    Args:
        group: a task's checkpoint subfolder (``TaskSpec.checkpoints``); each base directory's
            ``<group>/`` is searched before it, and instead of it for a ``role`` in
            :data:`TASK_ROLES` (except ``$TACTIC_CHECKPOINTS``, the user's own store, whose
            top level is always searched). A role of :data:`TOP_LEVEL_GROUP` has its shipped
            top level searched for its own group only (after the subfolder), never for
            another group or for ``group=None``.
        role: the role looked up.
    """
    bases = _base_dirs()
    env = os.environ.get(ENV_VAR)
    explicit = Path(env).expanduser() if env else None
    legacy = TOP_LEVEL_GROUP.get(role, (None,))[0]  # the group a shipped top-level file is for
    if group is None:
        return [d for d in bases if legacy is None or d == explicit]
    out = []
    for d in bases:
        out.append(d / group)
        # a directory the user named is searched at its top level too (their own store)
        if role not in TASK_ROLES or d == explicit or legacy == group:
            out.append(d)
    return out


def refused_top_level(role: str, group: str | None) -> Path | None:
    """The shipped top-level file of ``role`` that exists but was trained for another task
    group than ``group`` (:data:`TOP_LEVEL_GROUP`), or None."""
    if role not in TOP_LEVEL_GROUP or TOP_LEVEL_GROUP[role][0] == group:
        return None
    env = os.environ.get(ENV_VAR)
    explicit = Path(env).expanduser() if env else None
    for d in _base_dirs():
        if d != explicit and (d / SHIPPED[role]).is_file():
            return d / SHIPPED[role]
    return None


def _base_dirs() -> list[Path]:
    dirs = []
    env = os.environ.get(ENV_VAR)
    if env:
        dirs.append(Path(env).expanduser())
    here = Path(__file__).resolve().parent
    for d in (here / PACKAGE_DIR, here.parent / "checkpoints"):
        if d.is_dir() and d.resolve() not in {p.resolve() for p in dirs}:
            dirs.append(d)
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


def resolve_checkpoint(
    path: str | Path | None, role: str, required: bool = True, group: str | None = None
) -> Path | None:
    """The checkpoint file to load for ``role`` (a key of :data:`SHIPPED`).

    Args:
        path: an explicit file; takes precedence and must exist.
        role: which shipped checkpoint to look for when ``path`` is None.
        required: when False and ``path`` is None, a missing shipped file gives None.
        group: the task's checkpoint subfolder (``TaskSpec.checkpoints``; see
            :func:`checkpoint_dirs`).

    Raises:
        FileNotFoundError: with the searched directories and how to provide the file.
    """
    if path is not None:
        return check_file(path, f"{role} checkpoint")
    if role not in SHIPPED:
        raise KeyError(f"unknown checkpoint role {role!r}; known roles: {sorted(SHIPPED)}")
    dirs = checkpoint_dirs(group, role)
    for d in dirs:
        p = d / SHIPPED[role]
        if p.is_file():
            return check_file(p, f"{role} checkpoint")
    if not required:
        return None
    searched = ", ".join(str(d) for d in dirs) or "none"
    if group is not None and role in TASK_ROLES:
        searched += f" (the {group!r} subfolders: a {role} trained on this task's data)"
    refused = refused_top_level(role, group)
    if refused is not None:
        legacy, what = TOP_LEVEL_GROUP[role]
        searched += (
            f"; {refused} is not used: it was trained on {what}, a model of checkpoint group "
            f"{legacy!r}, not {'of the top level (maze-v0)' if group is None else repr(group)}"
        )
    how = (
        f"`bash {BASELINE_SCRIPT} [DATA] [CKPT_DIR]`, docs/baselines.md"
        if role in BASELINE_ROLES
        else "checkpoints/*.md and configs/ give the commands: tactic fit --config ..."
    )
    raise FileNotFoundError(
        f"{role} checkpoint {SHIPPED[role]} not found (searched: {searched}); pass its path, "
        f"set ${ENV_VAR} (or --checkpoints DIR) to a directory holding it, or train it ({how})"
    )
