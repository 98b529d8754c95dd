"""Simulated tasks as torchrl environments: an arm with a skin (base) and the tasks on it.

``make(name, **kw)`` builds a registered task (``ENVS``); see :mod:`tactic.envs.arm` for how
to add one (a new module + one registration).
"""

from __future__ import annotations

from torchrl.envs import EnvBase

from tactic.envs.arm import ENVS, ArmConfig, ArmEnv
from tactic.envs.bed_bathing import BedBathingConfig, BedBathingEnv  # registers "bed-bathing"
from tactic.envs.granular import GranularConfig, GranularEnv  # registers "granular"
from tactic.envs.maze import MazeConfig, MazeEnv, make_maze  # registers "maze", "maze-dynamic"
from tactic.envs.reach import ReachConfig, ReachEnv, make_reach  # registers "reach"
from tactic.envs.task import TaskSpec


def make(name: str, /, **kwargs) -> EnvBase:
    """Create a registered environment by name, e.g. ``make("maze", seed=0)``.

    Raises:
        KeyError: for an unknown name, listing the registered ones.
        TypeError: for a keyword the task does not accept.
    """
    return ENVS.make(name, **kwargs)


__all__ = [
    "ENVS",
    "ArmConfig",
    "ArmEnv",
    "BedBathingConfig",
    "BedBathingEnv",
    "GranularConfig",
    "GranularEnv",
    "MazeConfig",
    "MazeEnv",
    "ReachConfig",
    "ReachEnv",
    "TaskSpec",
    "make",
    "make_maze",
    "make_reach",
]
