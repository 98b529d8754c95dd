"""The robot bridge: what a control loop needs from an arm, in simulation or on hardware.

:class:`RobotInterface` (a Protocol, checked structurally): read ``q`` / ``qd``, send a
joint velocity command (rad/s, at the control rate, 40 Hz) that the arm's low-level joint
controller tracks, an emergency stop, and the current observation TensorDict (the keys of
:mod:`tactic.keys`).

- :class:`MujocoRobot`: a simulated task (``tactic.envs``); one command advances the
  simulation by one control period through its 1 kHz joint-impedance law.
- :class:`KinovaRobot`: a Kinova Gen3 through Kinova's Kortex Python API (``kortex_api``, not
  on the public registry: see docs/hardware.md), imported only when this class is built. The
  arm's own servo loop tracks the joint speeds; forces come from a :class:`SkinDriver`.

Examples:
    >>> from tactic.envs import make
    >>> bot = MujocoRobot(make("maze-v0", seed=0, images=False))
    >>> q, qd = bot.read()
    >>> bot.send_velocity(np.zeros(7)); isinstance(bot, RobotInterface), q.shape
    (True, (7,))
"""

from __future__ import annotations

import logging
import math
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys

log = logging.getLogger(__name__)


@runtime_checkable
class RobotInterface(Protocol):
    """An arm commanded in joint velocity.

    Attributes:
        n_dof: joints; control_dt: s between commands; qd_max: (n,) rad/s limits.
    """

    n_dof: int
    control_dt: float
    qd_max: np.ndarray

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (n,) rad and velocities (n,) rad/s."""
        ...

    def send_velocity(self, u: np.ndarray) -> None:
        """Command joint velocities (n,) rad/s (clipped to ``qd_max``); zeros after an e-stop."""
        ...

    def estop(self) -> None:
        """Stop now and refuse further motion until the robot is re-created."""
        ...

    def observe(self) -> TensorDictBase:
        """The current observation (``keys.OBS`` entries, goal, info flags)."""
        ...

    def close(self) -> None: ...


class MujocoRobot:
    """A simulated arm task as a :class:`RobotInterface`.

    Args:
        env: an :class:`~tactic.envs.ArmEnv` (image-free is enough for the kinematic
            controllers); reset here with ``seed`` unless ``reset=False``.
        seed: episode seed.
        skin: optional :class:`~tactic.hardware.SkinDriver` whose frames replace the
            simulated skin's ``keys.TACTILE`` (hardware-in-the-loop runs).
    """

    def __init__(self, env, seed: int = 0, reset: bool = True, skin=None) -> None:
        self.env, self.skin = env, skin
        self.n_dof = env.robot.n_dof
        self.control_dt = env.cfg.control_dt
        self.qd_max = np.asarray(env.qd_max, dtype=np.float64)
        self.estopped = False
        self.done = False
        if reset:
            env.set_seed(seed)
            self._td = env.reset()
        else:
            self._td = env._observe(clipped=False)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        d, ix = self.env.data, self.env.ix
        return d.qpos[ix.robot_qpos].copy(), d.qvel[ix.robot_dof].copy()

    def send_velocity(self, u: np.ndarray) -> None:
        u = np.zeros(self.n_dof) if self.estopped else np.asarray(u, dtype=np.float64)
        td = self._td.clone(recurse=False)
        td.set(
            keys.ACTION, torch.as_tensor(np.clip(u, -self.qd_max, self.qd_max), dtype=torch.float32)
        )
        self._td = self.env.step(td)["next"]
        self.done = bool(self._td.get(keys.DONE).item())

    def estop(self) -> None:
        self.estopped = True
        # the simulated arm has no brakes: hold it still by commanding zero velocity
        self.send_velocity(np.zeros(self.n_dof))

    def observe(self) -> TensorDictBase:
        td = self._td
        if self.skin is not None:
            frame = self.skin.latest()
            if frame is not None:
                td = td.clone(recurse=False)
                td.set(keys.TACTILE, torch.as_tensor(frame.forces))
        return td

    def goal_observation(self) -> TensorDictBase:
        return self.env.goal_observation()

    @property
    def task(self):
        return self.env.task

    def close(self) -> None:
        self.env.close()


KORTEX_HELP = (
    "the Kinova robot needs Kinova's Kortex Python API (kortex_api), which is not on PyPI: "
    "download the wheel (kortex_api-2.x.y-py3-none-any.whl) from Kinova's GitHub releases "
    "(Kinovarobotics/kortex, 'Kortex API' assets) and `pip install` it; see docs/hardware.md"
)


def _wrap_deg(x: np.ndarray) -> np.ndarray:
    """Kortex reports joint positions in [0, 360) deg; the model's are centred on 0."""
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


class KinovaRobot:
    """A Kinova Gen3 through the Kortex API, as a :class:`RobotInterface`.

    Joint velocities go to ``Base.SendJointSpeedsCommand`` (deg/s; the arm's servo loop
    tracks them), feedback comes from ``BaseCyclic.RefreshFeedback`` (positions and speeds
    in deg, deg/s), the e-stop is ``Base.ApplyEmergencyStop``. The end-effector pose is our
    robot model's forward kinematics of the measured q (the planner's own model).

    Args:
        ip, port, username, password: the arm's address and credentials (factory defaults).
        robot: the robot model (``load_robot("kinova3")`` when None).
        skin: a started :class:`~tactic.hardware.SkinDriver` (zeros when None, with a warning).
        goal: goal entries of the observation (e.g. ``goal_from_q(robot, q_goal)``).
        f_safe: N, for the observation's force-violation flag.

    Raises:
        ImportError: ``kortex_api`` is not installed (the message says where to get it).
    """

    def __init__(
        self,
        ip: str = "192.168.1.10",
        port: int = 10000,
        username: str = "admin",
        password: str = "admin",
        robot=None,
        skin=None,
        goal: dict | None = None,
        f_safe: float = 15.0,
        control_dt: float = 0.025,
    ) -> None:
        try:
            from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
            from kortex_api.autogen.client_stubs.BaseCyclicClientRpc import BaseCyclicClient
            from kortex_api.autogen.messages import Base_pb2, Session_pb2
            from kortex_api.RouterClient import RouterClient
            from kortex_api.SessionManager import SessionManager
            from kortex_api.TCPTransport import TCPTransport
        except ImportError as e:
            raise ImportError(KORTEX_HELP) from e
        from tactic.robots import load_robot

        self._Base_pb2 = Base_pb2
        self.robot = robot or load_robot("kinova3")
        self.n_dof = self.robot.n_dof
        self.qd_max = self.robot.qd_max.numpy().copy()
        self.control_dt = control_dt
        self.skin, self.goal, self.f_safe = skin, goal, f_safe
        self.estopped = False
        self._transport = TCPTransport()
        self._router = RouterClient(self._transport, lambda ex: log.error("kortex: %s", ex))
        self._transport.connect(ip, port)
        info = Session_pb2.CreateSessionInfo()
        info.username, info.password = username, password
        info.session_inactivity_timeout = 60000  # ms
        info.connection_inactivity_timeout = 2000  # ms: the arm stops if we go silent
        self._session = SessionManager(self._router)
        self._session.CreateSession(info)
        self.base = BaseClient(self._router)
        self.cyclic = BaseCyclicClient(self._router)
        if skin is None:
            log.warning("KinovaRobot without a skin driver: keys.TACTILE reads zeros")
        log.info("connected to the Kinova arm at %s:%d", ip, port)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        fb = self.cyclic.RefreshFeedback()
        pos = np.array([a.position for a in fb.actuators[: self.n_dof]])
        vel = np.array([a.velocity for a in fb.actuators[: self.n_dof]])
        return np.deg2rad(_wrap_deg(pos)), np.deg2rad(vel)

    def send_velocity(self, u: np.ndarray) -> None:
        u = np.zeros(self.n_dof) if self.estopped else np.asarray(u, dtype=np.float64)
        u = np.clip(u, -self.qd_max, self.qd_max)
        cmd = self._Base_pb2.JointSpeeds()
        for i, w in enumerate(np.rad2deg(u)):
            js = cmd.joint_speeds.add()
            js.joint_identifier, js.value, js.duration = i, float(w), 0
        self.base.SendJointSpeedsCommand(cmd)

    def estop(self) -> None:
        self.estopped = True
        self.base.ApplyEmergencyStop()
        log.error("Kinova e-stop applied; clear it on the arm (or its web app) before reuse")

    def observe(self) -> TensorDictBase:
        from tactic.hardware.transport import build_observation

        q, qd = self.read()
        frame = self.skin.latest() if self.skin is not None else None
        tactile = frame.forces if frame is not None else np.zeros(self.robot.n_taxels)
        dist = 0.0
        if self.goal and keys.GOAL_POS in self.goal:
            with torch.no_grad():
                p, _ = self.robot.ee_pose(torch.as_tensor(q, dtype=self.robot.q_min.dtype))
            dist = float(np.linalg.norm(p.numpy() - self.goal[keys.GOAL_POS]))
        return build_observation(self.robot, q, qd, tactile, self.goal, self.f_safe, dist)

    def close(self) -> None:
        if not self.estopped:
            self.base.Stop()
        self._session.CloseSession()
        self._transport.disconnect()


def velocity_toward(q: np.ndarray, q_target: np.ndarray, kp: float, qd_cap: np.ndarray):
    """``kp (q_target - q)`` (n,) rad/s scaled uniformly into ``|u_i| <= qd_cap_i`` (the
    direction is kept, as the sanity controllers do)."""
    u = kp * (np.asarray(q_target) - np.asarray(q))
    s = np.min(qd_cap / np.maximum(np.abs(u), 1e-12))
    return u * min(1.0, float(s)) if math.isfinite(s) else u


__all__ = ["KORTEX_HELP", "KinovaRobot", "MujocoRobot", "RobotInterface", "velocity_toward"]
