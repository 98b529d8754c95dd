"""Simulated tasks as torchrl environments, plus the skin, camera and proximity mask."""

from __future__ import annotations

from collections.abc import Callable

from tactic.envs.maze import MazeConfig, MazeEnv, make_maze

ENVS: dict[str, Callable] = {
    "maze": make_maze,
    "maze-dynamic": lambda **kw: make_maze(dynamic=True, **kw),
}


def make(name: str, **kwargs):
    """Create a registered environment by name, e.g. ``make("maze", seed=0)``.

    Raises:
        KeyError: for an unknown name, listing the registered ones.
    """
    if name not in ENVS:
        raise KeyError(f"unknown task {name!r}; known tasks: {sorted(ENVS)}")
    return ENVS[name](**kwargs)


__all__ = ["ENVS", "MazeConfig", "MazeEnv", "make", "make_maze"]
