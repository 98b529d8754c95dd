"""The driver's frames as the controllers' observation: the simulator's keys, units, order.

An observation built here has the entries a simulated arm task produces without images
(:class:`tactic.envs.ArmEnv`): ``keys.TACTILE`` (N_s,) float32 N in the layout's taxel order,
``keys.Q`` / ``keys.QD`` (n,) float32 rad, rad/s, ``keys.EE_POS`` (3,) m and ``keys.EE_QUAT``
(4,) (w, x, y, z) from the robot model's forward kinematics, the goal entries under
``keys.GOAL`` when given, and the ``keys.INFO`` flags; so a controller cannot tell a real
arm from the simulated one.

Examples:
    >>> from tactic.robots import load_robot
    >>> robot = load_robot()
    >>> td = build_observation(robot, np.array(robot.q_home), np.zeros(7), np.zeros(22))
    >>> td.get(keys.TACTILE).shape, td.get(keys.EE_QUAT).dtype
    (torch.Size([22]), torch.float32)
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.geometry import mat_to_quat
from tactic.hardware.driver import SkinFrame
from tactic.robots import Robot


def tactile_tensor(frame: SkinFrame, device: str | torch.device = "cpu") -> torch.Tensor:
    """``keys.TACTILE`` of a frame: (N_s,) float32 N."""
    return torch.as_tensor(np.asarray(frame.forces, dtype=np.float32), device=device)


def build_observation(
    robot: Robot,
    q: np.ndarray,
    qd: np.ndarray,
    tactile: np.ndarray,
    goal: dict | None = None,
    f_safe: float = 15.0,
    goal_distance: float = 0.0,
    device: str | torch.device = "cpu",
) -> TensorDict:
    """An observation TensorDict with the simulator's keys (no images).

    Args:
        robot: kinematics for the end-effector pose (float64 CPU model).
        q: (n,) rad; qd: (n,) rad/s; tactile: (N_s,) N.
        goal: full goal keys -> arrays (e.g. ``{keys.GOAL_Q: (n,)}``), or None.
        f_safe: N, for the ``FORCE_VIOLATION`` flag.
        goal_distance: m, the ``GOAL_DIST`` entry.

    Raises:
        ValueError: sizes that disagree with the robot.
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    tactile = np.asarray(tactile, dtype=np.float32).reshape(-1)
    if q.size != robot.n_dof or tactile.size != robot.n_taxels:
        raise ValueError(
            f"q has {q.size} entries and tactile {tactile.size}; robot "
            f"{robot.name} has {robot.n_dof} joints and {robot.n_taxels} taxels"
        )
    with torch.no_grad():
        p, R = robot.ee_pose(torch.as_tensor(q, dtype=robot.q_min.dtype))
    f32 = torch.float32

    def t(x):
        return torch.as_tensor(np.asarray(x), dtype=f32, device=device)

    b = lambda x: torch.tensor([bool(x)], device=device)  # noqa: E731
    parts = {
        keys.OBS: {
            keys.TACTILE[1]: t(tactile),
            keys.Q[1]: t(q),
            keys.QD[1]: t(np.asarray(qd, dtype=np.float64).reshape(-1)),
            keys.EE_POS[1]: t(p.numpy()),
            keys.EE_QUAT[1]: t(mat_to_quat(R.numpy())),
        },
        keys.INFO: {
            keys.SUCCESS[1]: b(False),
            keys.FORCE_VIOLATION[1]: b(tactile.max(initial=0.0) > f_safe),
            keys.ACTION_CLIPPED[1]: b(False),
            keys.GOAL_DIST[1]: t([goal_distance]),
            keys.UNSENSED_FORCE[1]: t([0.0]),  # a real skin cannot know what it missed
        },
    }
    if goal:
        parts[keys.GOAL] = {k[1]: t(v) for k, v in goal.items()}
    return TensorDict(parts, batch_size=[], device=device)


def goal_from_q(robot: Robot, q_goal: np.ndarray) -> dict:
    """Goal entries (``GOAL_Q``, ``GOAL_POS``, ``GOAL_QUAT``) of a goal configuration (n,) rad."""
    q_goal = np.asarray(q_goal, dtype=np.float64)
    with torch.no_grad():
        p, R = robot.ee_pose(torch.as_tensor(q_goal, dtype=robot.q_min.dtype))
    return {keys.GOAL_POS: p.numpy(), keys.GOAL_QUAT: mat_to_quat(R.numpy()), keys.GOAL_Q: q_goal}


__all__ = ["build_observation", "goal_from_q", "tactile_tensor"]
