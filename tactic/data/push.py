"""Data drivers of the Granular task: scripted pushes toward the target pile, random pushes.

Both move the paddle (:mod:`tactic.envs.granular`) through straight pushes: over the push's
start at the hover height, down to the push height, along the table to its end, and up
again. The end-effector motion becomes joint velocities through the arm's Jacobian
(damped least squares, :func:`ee_velocity_command`), so the commands are the task's own
action, joint velocities (n_dof,) rad/s at 40 Hz, like every other driver's
(:mod:`tactic.data.drivers`).

==============  ==========================================================================
push            expert: repeatedly the particle farthest outside the target pile is swept
                toward the pile's centre, with the particles in the paddle's way
random-push     random play: pushes of random start, direction and length in the workspace
==============  ==========================================================================

Neither needs a joint-space path: their registry entries say ``path=False``, so the
collection does not plan one (:class:`tactic.data.collect.Collector`). The expert's entry
says ``success_only=False``: its episodes are kept whether or not the pile is complete when
they end (a 30 s episode often ends before; every push is progress toward it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.data.drivers import DRIVERS


@dataclass
class PushConfig:
    """Straight pushes of the paddle, tracked in end-effector space."""

    push_speed: tuple[float, float] = (0.08, 0.15)  # m/s, paddle speed along a push, per episode
    travel_speed: float = 0.3  # m/s, largest speed between pushes
    kp: float = 3.0  # 1/s, end-effector position gain (higher oscillates with the impedance lag)
    kr: float = 2.0  # 1/s, orientation gain
    w_max: float = 1.0  # rad/s, largest commanded angular velocity
    damping: float = 0.05  # damped least squares lambda
    k_null: float = 0.5  # 1/s, pull toward the home posture in the Jacobian's null space
    tol: float = 0.015  # m, a waypoint counts as reached within this (and 0.1 rad)
    # s, a waypoint not reached in this time is given up (the paddle coming down on particles
    # it cannot reach through, a pose at the edge of the arm's reach)
    waypoint_timeout: float = 3.0
    behind: float = 0.02  # m, extra gap between the paddle and the particle at a push's start
    # expert: the push ends with the paddle this fraction of the pile radius short of its centre
    stop_short: float = 0.3
    outside: float = 1.0  # expert: particles beyond this times the pile radius are pushed
    max_pushes: int = 200  # per episode, a bound on the loop (an episode ends first)
    # random: push lengths, m
    length: tuple[float, float] = (0.05, 0.25)


def ee_velocity_command(
    robot, q: np.ndarray, v: np.ndarray, w: np.ndarray, damping: float, q_rest: np.ndarray,
    k_null: float,
) -> np.ndarray:  # fmt: skip
    """Joint velocities (n,) rad/s realising end-effector velocity ``v`` (3,) m/s and angular
    velocity ``w`` (3,) rad/s at ``q`` (n,) rad: ``u = J^T (J J^T + lambda^2 I)^-1 [v; w]``
    plus ``k_null (q_rest - q)`` projected onto the null space of ``J`` (6, n)."""
    J = robot.ee_jacobian(torch.as_tensor(q, dtype=robot.q_min.dtype)).double().numpy()
    JJt = J @ J.T + damping**2 * np.eye(6)
    J_pinv = J.T @ np.linalg.inv(JJt)  # (n, 6)
    u = J_pinv @ np.concatenate([v, w])
    # the exact null-space projector (the damped inverse's would leak the pull into the task)
    N = np.eye(len(q)) - np.linalg.pinv(J) @ J
    return u + N @ (k_null * (np.asarray(q_rest) - q))


def _quat_to_mat(qw: np.ndarray) -> np.ndarray:
    w, x, y, z = qw / np.linalg.norm(qw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def push_yaw(direction: np.ndarray) -> float:
    """rad, the hand's yaw (:meth:`GranularEnv.hand_pose`) whose paddle face pushes along the
    unit ``direction`` (2,); the paddle is symmetric, so the yaw is wrapped to [-pi/2, pi/2)."""
    # at yaw a the paddle's face normal (the hand's y axis) is (sin a, -cos a)
    a = math.atan2(direction[0], -direction[1])
    yaw = (a + math.pi / 2) % math.pi - math.pi / 2
    return yaw - math.pi if yaw >= math.pi / 2 else yaw  # the modulo can round up to pi / 2


class _Pusher:
    """Waypoint tracking of the paddle; subclasses choose the pushes (:meth:`next_push`)."""

    def __init__(self, cfg: PushConfig | None = None, dt: float = 0.025) -> None:
        self.cfg = cfg or PushConfig()
        self.dt = dt

    def reset(self, env, path, rng: np.random.Generator) -> None:
        self.env, self.rng = env, rng
        self.robot = env.robot
        self.qd_max = np.asarray(env.qd_max, dtype=np.float64)
        self.q_rest = np.asarray(env.robot.q_home, dtype=np.float64)
        self.speed = float(rng.uniform(*self.cfg.push_speed))
        self.waypoints: list[tuple[np.ndarray, float, float, float]] = []  # xy, h, yaw, speed
        self.pushes = 0
        self.given_up = 0  # waypoints abandoned after waypoint_timeout
        self._t_wp = 0.0  # s spent on the current waypoint

    def next_push(self, td: TensorDictBase) -> tuple[np.ndarray, np.ndarray] | None:
        """The next push's start and end (2,) m of the paddle's centre, or None (hold)."""
        raise NotImplementedError

    def _plan_push(self, start: np.ndarray, end: np.ndarray) -> None:
        c, ec = self.cfg, self.env.cfg
        d = end - start
        yaw = push_yaw(d / max(np.linalg.norm(d), 1e-9))
        self.waypoints = [
            (start, ec.hover_height, yaw, c.travel_speed),
            (start, ec.push_height, yaw, c.travel_speed),
            (end, ec.push_height, yaw, self.speed),
            (end, ec.hover_height, yaw, c.travel_speed),
        ]
        self.pushes += 1

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        c = self.cfg
        q = td.get(keys.Q).double().numpy()
        p = td.get(keys.EE_POS).double().numpy()
        R = _quat_to_mat(td.get(keys.EE_QUAT).double().numpy())
        for _ in range(8):  # skip reached waypoints, then fetch the next push when empty
            if not self.waypoints and self.pushes < c.max_pushes:
                push = self.next_push(td)
                if push is not None:
                    self._plan_push(*push)
            if not self.waypoints:
                return torch.zeros(len(q), dtype=torch.float32)
            xy, h, yaw, speed = self.waypoints[0]
            p_t, R_t = self.env.hand_pose(xy, h, yaw)
            e_p = p_t - p
            e_r = 0.5 * np.cross(R, R_t, axisa=0, axisb=0).sum(0)  # world frame, ~ angle axis
            reached = np.linalg.norm(e_p) < c.tol and np.linalg.norm(e_r) < 0.1
            if reached or self._t_wp >= c.waypoint_timeout:
                self.given_up += not reached
                self.waypoints.pop(0)
                self._t_wp = 0.0
                continue
            break
        else:  # only waypoints reached at once (a push of no length): hold this step
            return torch.zeros(len(q), dtype=torch.float32)
        self._t_wp += self.dt
        v = c.kp * e_p
        n = np.linalg.norm(v)
        if n > speed:
            v *= speed / n
        w = c.kr * e_r
        n = np.linalg.norm(w)
        if n > c.w_max:
            w *= c.w_max / n
        u = ee_velocity_command(self.robot, q, v, w, c.damping, self.q_rest, c.k_null)
        return torch.as_tensor(np.clip(u, -self.qd_max, self.qd_max), dtype=torch.float32)


def _pile(td: TensorDictBase) -> tuple[np.ndarray, float]:
    """The target pile's centre (2,) m and radius m from the goal entry."""
    g = td.get(keys.GOAL_PARTICLES).double().numpy()[:, :2]
    c = g.mean(0)
    return c, float(np.linalg.norm(g - c, axis=1).max())


@DRIVERS.register(
    "push", kind="expert", config="push", path=False, success_only=False,
    description="Granular expert: sweep the farthest stray particle into the pile",
)  # fmt: skip
class PushToPile(_Pusher):
    """Scripted gathering: the particle farthest outside the target pile (beyond ``outside``
    times its radius) is pushed along the line to the pile's centre, the paddle starting
    just behind it and stopping ``stop_short`` pile radii before the centre; the particles in
    the paddle's way go along. With no particle outside, the paddle holds over the pile."""

    def next_push(self, td: TensorDictBase) -> tuple[np.ndarray, np.ndarray] | None:
        c, sc = self.cfg, self.env.cfg.scene
        centre, radius = _pile(td)
        pts = td.get(keys.PARTICLES).double().numpy()[:, :2]
        dist = np.linalg.norm(pts - centre, axis=1)
        far = int(np.argmax(dist))
        if dist[far] <= c.outside * radius:
            return None
        d = (centre - pts[far]) / dist[far]  # push direction
        gap = sc.particle_radius + sc.paddle_size[1] / 2 + c.behind
        return pts[far] - gap * d, centre - c.stop_short * radius * d


@DRIVERS.register(
    "random-push", kind="random", config="push", path=False,
    description="Granular random play: pushes of random start, direction, length",
)  # fmt: skip
class RandomPush(_Pusher):
    """Random pushes: the start uniform in the task's workspace, the direction uniform, the
    length ``U(length)``, the end kept inside the workspace."""

    def next_push(self, td: TensorDictBase) -> tuple[np.ndarray, np.ndarray]:
        ec, rng = self.env.cfg, self.rng
        lo = np.array([ec.workspace_x[0], ec.workspace_y[0]])
        hi = np.array([ec.workspace_x[1], ec.workspace_y[1]])
        start = rng.uniform(lo, hi)
        a = rng.uniform(-math.pi, math.pi)
        end = np.clip(start + rng.uniform(*self.cfg.length) * np.array([math.cos(a), math.sin(a)]),
                      lo, hi)  # fmt: skip
        return start, end


__all__ = ["PushConfig", "PushToPile", "RandomPush", "ee_velocity_command", "push_yaw"]
