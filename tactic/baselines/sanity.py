"""Sanity controllers: what a task must defeat before it can test the method.

Both command joint velocities (rad/s) at the task's control rate, read only proprioception
and the goal, and never look at contact. Velocities are scaled uniformly into the robot's
limits, so the commanded direction is kept.

- :class:`JointP` (``joint-p``): ``u = K_p (q_goal - q)``, the oracle that is handed the goal
  configuration ``keys.GOAL_Q`` (an IK solution known to the task). If it solves a task,
  pushing straight through whatever lies between start and goal works there.
- :class:`StraightEE` (``straight-ee``): the end effector moves on a straight line to the goal
  pose, ``u = J^T (J J^T + lambda^2 I)^{-1} [v; omega]`` with ``v = K_x (p_g - p)`` capped at
  ``v_max`` and ``omega = K_r e_R`` (damped least squares), so it needs no IK solution.

Examples:
    >>> from tactic.envs import make
    >>> from tactic.baselines import JointP
    >>> env = make("maze", seed=0, images=False)
    >>> policy = JointP(env.robot.qd_max)
    >>> td = env.reset()
    >>> policy.reset()
    >>> td = env.rollout(5, policy=policy, auto_reset=False, tensordict=td)
    >>> td["action"].shape
    torch.Size([5, 7])
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.envs.task import TaskSpec
from tactic.planners.controller import CONTROLLERS
from tactic.planners.costs import quat_to_matrix
from tactic.robots import DEFAULT_ROBOT, Robot, load_robot


def _scale_into(u: torch.Tensor, limit: torch.Tensor) -> torch.Tensor:
    """``u`` (..., n) shrunk uniformly until every |u_i| <= limit_i (direction kept)."""
    s = (limit / u.abs().clamp(min=1e-12)).amin(-1, keepdim=True).clamp(max=1.0)
    return u * s


def orientation_error(R: torch.Tensor, R_goal: torch.Tensor) -> torch.Tensor:
    """World-frame rotation error (..., 3), rad: ``0.5 sum_i r_i x g_i`` of the matrices' columns.

    Its direction is the axis taking ``R`` towards ``R_goal`` and its norm ``sin(angle)``,
    which is what a proportional orientation law needs (no branch at 180 deg).
    """
    return 0.5 * torch.linalg.cross(R, R_goal, dim=-2).sum(-1)


class _Base(TensorDictModuleBase):
    """Shared bookkeeping: observation checks, writing the action (a torchrl-style module)."""

    needs_goal_observation = False  # the goal is read from every observation's goal entries
    in_keys: list = [keys.Q]
    out_keys = [keys.ACTION]

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Nothing to clear: both controllers are stateless between steps."""

    def _write(self, td: TensorDictBase, u: torch.Tensor) -> TensorDictBase:
        if not torch.isfinite(u).all():
            raise FloatingPointError(f"{type(self).__name__}: non-finite action from {u}")
        td.set(keys.ACTION, u.to(torch.float32).to(td.device))
        return td


@dataclass
class JointPConfig:
    kp: float = 2.0  # K_p, 1/s: joint-space proportional gain
    speed_scale: float = 1.0  # fraction of the robot's joint speed limits used


class JointP(_Base):
    """Oracle joint-goal P-controller (``joint-p``); reads ``keys.Q`` and ``keys.GOAL_Q``.

    Args:
        qd_max: (n,) joint speed limits, rad/s.
        cfg: gains.
    """

    in_keys = [keys.Q, keys.GOAL_Q]

    def __init__(self, qd_max: torch.Tensor, cfg: JointPConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or JointPConfig()
        self.limit = torch.as_tensor(qd_max, dtype=torch.float64) * self.cfg.speed_scale

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        q = td.get(keys.Q).to(torch.float64)
        q_goal = td.get(keys.GOAL_Q).to(torch.float64)
        return self._write(td, _scale_into(self.cfg.kp * (q_goal - q), self.limit))


@dataclass
class StraightEEConfig:
    kp_pos: float = 2.0  # K_x, 1/s: position gain
    kp_rot: float = 1.0  # K_r, 1/s: orientation gain
    v_max: float = 0.15  # m/s, cap on the straight-line speed
    damping: float = 0.05  # lambda, damped least squares
    speed_scale: float = 1.0  # fraction of the robot's joint speed limits used


class StraightEE(_Base):
    """Straight-line end-effector motion by damped least squares (``straight-ee``).

    Reads ``keys.Q``, ``keys.GOAL_POS`` and ``keys.GOAL_QUAT``.

    Args:
        robot: the arm's kinematics (float64 is used internally).
        cfg: gains and limits.
    """

    in_keys = [keys.Q, keys.GOAL_POS, keys.GOAL_QUAT]

    def __init__(self, robot: Robot, cfg: StraightEEConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or StraightEEConfig()
        self.robot = robot.to(dtype=torch.float64)
        self.limit = self.robot.qd_max.to(torch.float64) * self.cfg.speed_scale

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        c = self.cfg
        q = td.get(keys.Q).to(torch.float64)
        p_goal = td.get(keys.GOAL_POS).to(torch.float64)
        R_goal = quat_to_matrix(td.get(keys.GOAL_QUAT).to(torch.float64))
        p, R = self.robot.ee_pose(q)
        v = c.kp_pos * (p_goal - p)
        speed = v.norm()
        if speed > c.v_max:
            v = v * (c.v_max / speed)
        twist = torch.cat([v, c.kp_rot * orientation_error(R, R_goal)])  # (6,)
        J = self.robot.ee_jacobian(q)  # (6, n)
        JJt = J @ J.T + c.damping**2 * torch.eye(6, dtype=J.dtype)
        u = J.T @ torch.linalg.solve(JJt, twist)
        return self._write(td, _scale_into(u, self.limit))


def _robot(task: TaskSpec | None, robot: Robot | None) -> Robot:
    if robot is not None:
        return robot
    return load_robot(task.robot, skin=task.skin) if task is not None else load_robot(DEFAULT_ROBOT)


@CONTROLLERS.register(
    "joint-p", description="oracle joint-space P-controller to the goal q", uses_images=False
)
def build_joint_p(
    task: TaskSpec | None = None,
    robot: Robot | None = None,
    kp: float = JointPConfig.kp,
    speed_scale: float = JointPConfig.speed_scale,
) -> JointP:
    """``joint-p``: :class:`JointP` with the robot's speed limits (the task's robot)."""
    return JointP(_robot(task, robot).qd_max, JointPConfig(kp, speed_scale))


@CONTROLLERS.register(
    "straight-ee", description="straight end-effector line, damped LSQ", uses_images=False
)
def build_straight_ee(
    task: TaskSpec | None = None,
    robot: Robot | None = None,
    kp_pos: float = StraightEEConfig.kp_pos,
    kp_rot: float = StraightEEConfig.kp_rot,
    v_max: float = StraightEEConfig.v_max,
    damping: float = StraightEEConfig.damping,
) -> StraightEE:
    """``straight-ee``: :class:`StraightEE` on the task's robot."""
    cfg = StraightEEConfig(kp_pos, kp_rot, v_max, damping)
    return StraightEE(_robot(task, robot), cfg)
