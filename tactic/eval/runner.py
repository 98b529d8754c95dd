"""Closed-loop episodes: a named controller against a ``tactic.envs`` task."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from tactic import keys
from tactic.eval.metrics import force_violations, mean_action_magnitude, mean_jerk

log = logging.getLogger(__name__)


@dataclass
class EpisodeTrace:
    """Per-step record of one episode (time along axis 0)."""

    seed: int
    forces: list = field(default_factory=list)  # (22,) N
    actions: list = field(default_factory=list)  # (7,) rad/s
    goal_dist: list = field(default_factory=list)  # m
    unsensed: list = field(default_factory=list)  # N
    plan_ms: list = field(default_factory=list)
    frames: list = field(default_factory=list)  # RGB frames, when recorded
    success: bool = False
    steps: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            "forces": np.asarray(self.forces, dtype=np.float32).reshape(-1, 22),
            "actions": np.asarray(self.actions, dtype=np.float32).reshape(-1, 7),
            "goal_dist": np.asarray(self.goal_dist, dtype=np.float32),
            "unsensed": np.asarray(self.unsensed, dtype=np.float32),
        }


def run_episode(env, controller, seed: int, record_frames: bool = False) -> EpisodeTrace:
    """Run one seeded episode to success or timeout."""
    env.set_seed(seed)
    td = env.reset()
    goal = env.goal_observation() if controller.needs_goal_observation else None
    controller.reset(goal_observation=goal)
    tr = EpisodeTrace(seed=seed)
    while True:
        t = time.perf_counter()
        controller(td)
        tr.plan_ms.append((time.perf_counter() - t) * 1e3)
        tr.actions.append(td.get(keys.ACTION).cpu().numpy().copy())
        out = env.step(td)["next"]
        tr.forces.append(out.get(keys.TACTILE).cpu().numpy())
        tr.goal_dist.append(float(out.get(keys.GOAL_DIST)))
        tr.unsensed.append(float(out.get(keys.UNSENSED_FORCE)))
        if record_frames and keys.RGB in out.keys(True):
            tr.frames.append(out.get(keys.RGB).cpu().numpy())
        tr.steps += 1
        if out.get(keys.DONE).item():
            tr.success = bool(out.get(keys.SUCCESS).item())
            return tr
        td = out


def episode_record(tr: EpisodeTrace, dt: float, f_safe: float) -> dict:
    """The per-episode row of ``episodes.csv``."""
    a = tr.arrays()
    return {
        "seed": tr.seed,
        "success": tr.success,
        "steps": tr.steps,
        "ttc_s": tr.steps * dt if tr.success else float("nan"),
        "fv": force_violations(a["forces"], f_safe),
        "jerk": mean_jerk(a["actions"], dt),
        "action_mag": mean_action_magnitude(a["actions"]),
        "max_force": float(a["forces"].max()) if len(a["forces"]) else 0.0,
        "max_unsensed": float(a["unsensed"].max()) if len(a["unsensed"]) else 0.0,
        "final_goal_dist": float(a["goal_dist"][-1]) if len(a["goal_dist"]) else float("nan"),
        "plan_ms_median": float(np.median(tr.plan_ms)) if tr.plan_ms else float("nan"),
    }


def save_trace(tr: EpisodeTrace, path: Path) -> None:
    np.savez_compressed(path, **tr.arrays(), success=tr.success, seed=tr.seed)


def torch_threads(n: int | None) -> None:
    if n:
        torch.set_num_threads(n)
