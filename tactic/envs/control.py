"""Joint-space compliant (impedance) tracking of commanded joint velocities.

The planner commands joint velocities ``u`` (rad/s) at 40 Hz; this law runs at the physics
rate (1 kHz) below it, as in the paper's stack. A desired configuration integrates the
command, ``q_des <- q_des + dt u``, but is kept within ``max_error`` of the measured ``q``:
when a link is blocked by contact the reference cannot wind up, so the torque (and thus the
contact force) stays bounded by ``kp * max_error + kd * |u|`` per joint. Gravity is
compensated by MuJoCo's body ``gravcomp`` where the robot's description says its firmware
does (the Gen3's does). The default gains are the robot's (``Robot.kp``, ``Robot.kd``).

    tau = kp (q_des - q) + kd (u - qd),   clipped to the actuator limits.

(robosuite 1.5.2's JOINT_VELOCITY controller cannot be constructed: it assigns a read-only
property. This is our replacement.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from tactic.robots import Robot


@dataclass
class ImpedanceConfig:
    """Gains of the joint-space compliant controller (per joint, base to hand).

    ``kp``/``kd`` left as None take the robot's defaults (see :meth:`JointImpedance.for_robot`).
    """

    kp: tuple[float, ...] | None = None  # N m / rad; None: Robot.kp
    kd: tuple[float, ...] | None = None  # N m s / rad; None: Robot.kd
    max_error: float = 0.05  # rad, |q_des - q| bound (anti wind-up under contact)


class JointImpedance:
    """Stateful velocity-to-torque law; one instance per environment.

    Args:
        cfg: gains (all given: ``kp`` and ``kd`` must not be None here) and the error bound.
        torque_limit: (n,) actuator torque limits, N m.
    """

    def __init__(self, cfg: ImpedanceConfig, torque_limit: np.ndarray) -> None:
        if cfg.kp is None or cfg.kd is None:
            raise ValueError("JointImpedance needs kp and kd; use JointImpedance.for_robot")
        self.cfg = cfg
        self.kp = np.asarray(cfg.kp, dtype=np.float64)
        self.kd = np.asarray(cfg.kd, dtype=np.float64)
        self.torque_limit = np.asarray(torque_limit, dtype=np.float64)
        if not self.kp.shape == self.kd.shape == self.torque_limit.shape:
            raise ValueError(
                f"kp {self.kp.shape}, kd {self.kd.shape} and torque_limit "
                f"{self.torque_limit.shape} must have one entry per joint"
            )
        self.q_des: np.ndarray | None = None

    @classmethod
    def for_robot(
        cls, cfg: ImpedanceConfig, robot: Robot, torque_limit: np.ndarray
    ) -> JointImpedance:
        """The law with ``cfg``'s gains, the robot's defaults where ``cfg`` leaves them None."""
        kp = robot.kp if cfg.kp is None else cfg.kp
        kd = robot.kd if cfg.kd is None else cfg.kd
        return cls(replace(cfg, kp=tuple(kp), kd=tuple(kd)), torque_limit)

    def reset(self, q: np.ndarray) -> None:
        self.q_des = np.array(q, dtype=np.float64)

    def torque(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Joint torques (n,) N m for one physics step of length ``dt`` (s)."""
        if self.q_des is None:
            raise RuntimeError("call reset(q) before torque()")
        e = np.clip(self.q_des + dt * u - q, -self.cfg.max_error, self.cfg.max_error)
        self.q_des = q + e
        tau = self.kp * e + self.kd * (u - qd)
        return np.clip(tau, -self.torque_limit, self.torque_limit)
