"""Exoskeleton teleoperation: 7 Dynamixel joint angles + a trigger -> Kinova joint velocities.

The exoskeleton is a scaled replica of the Gen3 with one Dynamixel XL330-M288-T per joint
(torque off, moved by the operator) and an XL330-M077-T in the trigger handle.

1. **Reading** (:class:`DynamixelExoskeleton`, ``dynamixel-sdk`` imported when built): one
   ``GroupSyncRead`` of Present Position (address 132, 4 bytes, 4096 ticks per turn) of all
   eight servos per 40 Hz step.
2. **Paired initialisation** (:func:`pair`): the robot stands at a known pairing pose ``q0``
   and the operator holds the exoskeleton in the same pose; the mean of a still window of
   readings is ``theta0``. Then ``q_target = q0 + s * (theta - theta0)`` with the per-joint
   mounting signs ``s``. A window that is not still (std above ``still_tol``) is refused.
3. **Safety** (:class:`TeleopSafety`), every step: the dead-man trigger must be held (else
   zero velocity); a target that jumps more than ``max_jump`` rad between two reads (a
   servo glitch or a dropped bus frame) stops the robot; targets are clamped into the
   model's joint limits less ``limit_margin``; the command ``kp (q_target - q)`` is scaled
   into ``speed_fraction * qd_max``; motion engages only once the target is within
   ``engage_tol`` of the robot (no lunge after a re-grab).
4. **Recording** (:class:`Teleoperator`): while the trigger is held, rows (observation, the
   executed command) are kept; releasing it ends the episode, which is written in the
   dataset format of :mod:`tactic.data.storage` as an ``expert`` episode.

:class:`SimulatedExoskeleton` replays a joint trajectory as exoskeleton readings (in its own
angle frame, with noise and a trigger schedule), so demonstrations can be teleoperated into
the MuJoCo arm (:class:`~tactic.hardware.robot.MujocoRobot`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from tactic import keys

log = logging.getLogger(__name__)

TICKS_PER_TURN = 4096  # XL330 position resolution
ADDR_TORQUE_ENABLE = 64  # XL330 control table (protocol 2.0)
ADDR_PRESENT_POSITION = 132
LEN_PRESENT_POSITION = 4


@dataclass
class ExoReading:
    """One read: ``angles`` (7,) rad (servo frame, 0 at tick 2048), ``trigger`` held,
    ``trigger_angle`` rad from its rest position, ``t`` host monotonic s."""

    angles: np.ndarray
    trigger: bool
    trigger_angle: float
    t: float


@dataclass
class ExoConfig:
    port: str = "/dev/ttyUSB0"  # U2D2 / USB serial adapter
    baudrate: int = 57600  # XL330 factory default
    joint_ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)  # servo ids, base to wrist
    trigger_id: int = 8
    trigger_threshold: float = 0.35  # rad (20 deg) of trigger travel = held
    rate_hz: float = 40.0  # reads per second (the control rate)


def ticks_to_rad(ticks: np.ndarray) -> np.ndarray:
    """Present Position ticks -> rad, 0 at the servo's centre (2048)."""
    return (np.asarray(ticks, dtype=np.float64) - TICKS_PER_TURN // 2) * (
        2 * math.pi / TICKS_PER_TURN
    )


class DynamixelExoskeleton:
    """The real exoskeleton on a Dynamixel bus (protocol 2.0).

    Args:
        cfg: port, baud rate, servo ids, trigger threshold.

    Raises:
        ImportError: ``dynamixel-sdk`` is missing (``pip install dynamixel-sdk`` or the
            ``hardware`` extra).
        ConnectionError: the port cannot be opened or a servo does not answer.
    """

    def __init__(self, cfg: ExoConfig | None = None) -> None:
        try:
            import dynamixel_sdk as dxl
        except ImportError as e:
            raise ImportError(
                "the exoskeleton needs dynamixel-sdk: pip install dynamixel-sdk "
                "(or pip install 'tactic[hardware]')"
            ) from e
        self.cfg = cfg = cfg or ExoConfig()
        self._dxl = dxl
        self.port = dxl.PortHandler(cfg.port)
        self.packet = dxl.PacketHandler(2.0)
        try:  # pyserial raises SerialException (an OSError) for a missing device
            opened = self.port.openPort() and self.port.setBaudRate(cfg.baudrate)
        except OSError as e:
            raise ConnectionError(f"cannot open {cfg.port} at {cfg.baudrate} baud: {e}") from e
        if not opened:
            raise ConnectionError(f"cannot open {cfg.port} at {cfg.baudrate} baud")
        self.ids = (*cfg.joint_ids, cfg.trigger_id)
        self.sync = dxl.GroupSyncRead(
            self.port, self.packet, ADDR_PRESENT_POSITION, LEN_PRESENT_POSITION
        )
        for i in self.ids:
            # the joints are moved by hand: torque off (the trigger's spring is mechanical)
            self.packet.write1ByteTxRx(self.port, i, ADDR_TORQUE_ENABLE, 0)
            if not self.sync.addParam(i):
                raise ConnectionError(f"servo {i}: cannot add it to the sync read")
        self.trigger_rest = float(self._read_ticks()[-1])

    def _read_ticks(self) -> np.ndarray:
        res = self.sync.txRxPacket()
        if res != self._dxl.COMM_SUCCESS:
            raise ConnectionError(f"exoskeleton bus: {self.packet.getTxRxResult(res)}")
        out = []
        for i in self.ids:
            if not self.sync.isAvailable(i, ADDR_PRESENT_POSITION, LEN_PRESENT_POSITION):
                raise ConnectionError(f"servo {i} did not answer the sync read")
            v = self.sync.getData(i, ADDR_PRESENT_POSITION, LEN_PRESENT_POSITION)
            out.append(v - (1 << 32) if v >= 1 << 31 else v)  # signed 32-bit
        return np.array(out, dtype=np.float64)

    def read(self) -> ExoReading:
        ticks = self._read_ticks()
        trig = (ticks[-1] - self.trigger_rest) * (2 * math.pi / TICKS_PER_TURN)
        return ExoReading(
            ticks_to_rad(ticks[:-1]),
            abs(trig) > self.cfg.trigger_threshold,
            float(trig),
            time.monotonic(),
        )

    def close(self) -> None:
        self.port.closePort()


class SimulatedExoskeleton:
    """Exoskeleton readings from a robot joint trajectory (the operator's intent).

    The readings are in the exoskeleton's own frame: ``theta = theta0 + s * (q(t) - q0)``
    plus Gaussian noise, so that :func:`pair` has an offset and signs to recover.

    Args:
        trajectory: ``t`` s -> robot joints (n,) rad the operator moves toward.
        q0: the pairing pose (n,) rad (the trajectory at t = 0 is usually it).
        theta0: (n,) rad, the exoskeleton's angles at the pairing pose.
        signs: (n,) +-1 mounting signs.
        trigger: ``t`` s -> held.
        dt: s advanced per read (the control period; reads are simulated time).
        noise: rad, reading noise std.
        seed: noise stream.
    """

    def __init__(
        self,
        trajectory: Callable[[float], np.ndarray],
        q0: np.ndarray,
        theta0: np.ndarray,
        signs: np.ndarray,
        trigger: Callable[[float], bool],
        dt: float = 0.025,
        noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.trajectory, self.trigger = trajectory, trigger
        self.q0, self.theta0 = np.asarray(q0, float), np.asarray(theta0, float)
        self.signs = np.asarray(signs, float)
        self.dt, self.noise, self.t = dt, noise, 0.0
        self.rng = np.random.default_rng(seed)

    def read(self) -> ExoReading:
        q = np.asarray(self.trajectory(self.t), dtype=np.float64)
        theta = self.theta0 + self.signs * (q - self.q0)
        if self.noise:
            theta = theta + self.rng.normal(0.0, self.noise, theta.shape)
        held = bool(self.trigger(self.t))
        out = ExoReading(theta, held, 0.6 if held else 0.0, self.t)
        self.t += self.dt
        return out

    def close(self) -> None:
        pass


@dataclass
class ExoAlignment:
    """``q_target = q0 + signs * (theta - theta0)``, each (n,)."""

    q0: np.ndarray
    theta0: np.ndarray
    signs: np.ndarray

    def target(self, theta: np.ndarray) -> np.ndarray:
        return self.q0 + self.signs * (np.asarray(theta) - self.theta0)


def pair(
    readings: list[ExoReading], q0: np.ndarray, signs: np.ndarray, still_tol: float = 0.01
) -> ExoAlignment:
    """The paired initialisation from readings taken while exoskeleton and robot hold the
    same pose ``q0`` (n,) rad; ``signs`` (n,) the mounting directions.

    Raises:
        ValueError: fewer than 2 readings, or a joint whose readings moved (std above
            ``still_tol`` rad): hold the exoskeleton still in the pairing pose and retry.
    """
    if len(readings) < 2:
        raise ValueError("pairing needs at least 2 readings")
    th = np.stack([r.angles for r in readings])
    std = th.std(axis=0)
    if np.any(std > still_tol):
        j = int(np.argmax(std))
        raise ValueError(
            f"pairing refused: joint {j} moved (std {std[j]:.4f} rad > "
            f"{still_tol}); hold the exoskeleton still in the pairing pose"
        )
    signs = np.asarray(signs, dtype=np.float64)
    if not np.all(np.abs(signs) == 1):
        raise ValueError(f"signs must be +-1 per joint, got {signs}")
    return ExoAlignment(np.asarray(q0, dtype=np.float64), th.mean(axis=0), signs)


@dataclass
class SafetyConfig:
    kp: float = 4.0  # 1/s: target tracking gain (a 0.25 s time constant at 40 Hz)
    speed_fraction: float = 0.5  # of the robot's qd_max: teleop never runs the arm flat out
    limit_margin: float = 0.05  # rad kept from every joint limit
    max_jump: float = 0.3  # rad between two reads at 40 Hz (12 rad/s): a glitch, not a hand
    engage_tol: float = 0.15  # rad: follow only once the target is this close to the robot


@dataclass
class SafetyDecision:
    """What :class:`TeleopSafety` decided: ``u`` (n,) rad/s, ``target`` (n,) rad (clamped),
    ``moving``, and ``events`` (human-readable reasons)."""

    u: np.ndarray
    target: np.ndarray
    moving: bool
    events: list[str] = field(default_factory=list)


class TeleopSafety:
    """Dead-man, jump, joint-limit, engagement and velocity checks on exoskeleton targets.

    Args:
        q_min, q_max, qd_max: (n,) the robot model's limits (rad, rad/s).
        cfg: thresholds.
    """

    def __init__(self, q_min, q_max, qd_max, cfg: SafetyConfig | None = None) -> None:
        self.cfg = cfg or SafetyConfig()
        self.lo = np.asarray(q_min, float) + self.cfg.limit_margin
        self.hi = np.asarray(q_max, float) - self.cfg.limit_margin
        self.cap = np.asarray(qd_max, float) * self.cfg.speed_fraction
        self.reset()

    def reset(self) -> None:
        self.engaged = False
        self.faulted = False
        self._last: np.ndarray | None = None

    def __call__(self, q: np.ndarray, target: np.ndarray, trigger: bool) -> SafetyDecision:
        cfg, n = self.cfg, len(self.lo)
        zero, events = np.zeros(n), []
        if self._last is not None and np.max(np.abs(target - self._last)) > cfg.max_jump:
            j = int(np.argmax(np.abs(target - self._last)))
            self.faulted = True
            events.append(
                f"target jump on joint {j}: {abs(target[j] - self._last[j]):.3f} rad "
                f"> {cfg.max_jump} rad; stopped (re-pair to continue)"
            )
        self._last = np.asarray(target, float).copy()
        clamped = np.clip(target, self.lo, self.hi)
        for j in np.flatnonzero(clamped != target):
            events.append(f"joint {j} target clamped to its limit ({clamped[j]:.3f} rad)")
        if self.faulted:
            return SafetyDecision(zero, clamped, False, events)
        if not trigger:
            self.engaged = False
            return SafetyDecision(zero, clamped, False, events + ["dead-man trigger released"])
        err = clamped - np.asarray(q, float)
        if not self.engaged:
            if np.max(np.abs(err)) > cfg.engage_tol:
                j = int(np.argmax(np.abs(err)))
                return SafetyDecision(
                    zero,
                    clamped,
                    False,
                    events
                    + [
                        f"not engaged: joint {j} is {err[j]:+.3f} rad from the exoskeleton "
                        f"(> {cfg.engage_tol}); bring the exoskeleton to the robot's pose"
                    ],
                )
            self.engaged = True
            events.append("engaged")
        u = cfg.kp * err
        s = float(np.min(self.cap / np.maximum(np.abs(u), 1e-12)))
        if s < 1.0:
            u = u * s
            events.append("velocity capped")
        return SafetyDecision(u, clamped, True, events)


class Teleoperator:
    """The 40 Hz teleoperation loop: exoskeleton -> safety -> robot, recording episodes.

    Args:
        exo: a :class:`DynamixelExoskeleton` or :class:`SimulatedExoskeleton`.
        robot: a :class:`~tactic.hardware.robot.RobotInterface`.
        alignment: from :func:`pair`.
        safety: the checks (built from ``model``'s limits when None).
        model: the robot model (limits, forward kinematics of the hindsight goal).
        realtime: sleep to hold the control rate (False: as fast as the robot steps).
    """

    def __init__(
        self, exo, robot, alignment: ExoAlignment, model, safety=None, realtime: bool = False
    ) -> None:
        self.exo, self.robot, self.alignment, self.model = exo, robot, alignment, model
        self.safety = safety or TeleopSafety(model.q_min.numpy(), model.q_max.numpy(), robot.qd_max)
        self.realtime = realtime

    def step(self) -> tuple[SafetyDecision, ExoReading]:
        """One read, check and command."""
        r = self.exo.read()
        q, _ = self.robot.read()
        d = self.safety(q, self.alignment.target(r.angles), r.trigger)
        for e in d.events:
            if e != "velocity capped":
                log.info("teleop: %s", e)
        self.robot.send_velocity(d.u)
        return d, r

    def record_episode(self, max_steps: int = 2400, wait_steps: int = 400) -> tuple[list, list]:
        """Wait (up to ``wait_steps``) for the trigger, then record until it is released or
        ``max_steps`` commands; returns (rows, actions) as :func:`rows_to_episode` takes them.

        Raises:
            TimeoutError: the trigger was not pressed within ``wait_steps``.
            RuntimeError: the safety checks stopped the robot (a target jump).
        """
        dt = self.robot.control_dt
        for _ in range(wait_steps):
            d, r = self.step()
            if d.moving:
                break
            self._pace(dt)
        else:
            raise TimeoutError(f"the exoskeleton did not engage within {wait_steps} steps")
        rows, actions = [self.robot.observe()], []
        while len(actions) < max_steps:
            d, r = self.step()
            if self.safety.faulted:
                raise RuntimeError("teleop stopped by the safety checks; episode discarded")
            if not d.moving:
                break
            actions.append(torch.as_tensor(d.u, dtype=torch.float32))
            rows.append(self.robot.observe())
            self._pace(dt)
        return rows, actions

    def _pace(self, dt: float) -> None:
        if self.realtime:
            time.sleep(dt)


def episode_from_rows(rows: list, actions: list, model) -> TensorDict:
    """A stored (rows,) episode from teleop rows: goal entries from the last row when the
    observations carry none (a hindsight goal: where the demonstration ended), done flags
    on the last row only (``TERMINATED`` when it succeeded, else ``TRUNCATED``)."""
    from tactic.data.collect import rows_to_episode
    from tactic.hardware.transport import goal_from_q

    last = rows[-1]
    if keys.GOAL_Q not in last.keys(True):
        goal = goal_from_q(model, last.get(keys.Q).double().numpy())
        rows = [r.clone(recurse=False) for r in rows]
        for r in rows:
            for k, v in goal.items():
                r.set(k, torch.as_tensor(v, dtype=torch.float32))
    n = len(rows)
    success = bool(last.get(keys.SUCCESS).item())
    rows = [r.clone(recurse=False) for r in rows]
    for i, r in enumerate(rows):
        end = i == n - 1
        r.set(keys.DONE, torch.tensor([end]))
        r.set(keys.TERMINATED, torch.tensor([end and success]))
        r.set(keys.TRUNCATED, torch.tensor([end and not success]))
    return rows_to_episode(rows, actions, images=False)


def write_teleop_episode(
    root: str | Path,
    td,
    model,
    task: str,
    control_dt: float,
    f_safe: float,
    info: dict | None = None,
) -> Path:
    """Append ``td`` as the next ``expert`` episode of dataset ``root`` (created with its
    ``metadata.json`` when new), then rewrite ``index.json``."""
    from tactic.data.metadata import _versions
    from tactic.data.storage import (
        FORMAT_VERSION,
        META_FILE,
        episode_name,
        read_json,
        row_spec,
        scan_episodes,
        write_episode,
        write_index,
        write_json_atomic,
    )

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    meta_path = root / META_FILE
    spec = row_spec(td)
    if meta_path.is_file():
        meta = read_json(meta_path, f"dataset {root}")
        if meta["row_keys"] != spec:
            raise ValueError(f"dataset {root} stores other row keys than this episode")
    else:
        layout = model.layout
        layout_bytes = Path(layout.path).read_bytes()
        meta = {
            "format_version": FORMAT_VERSION,
            "task": task,
            "source": "exoskeleton teleop",
            "robot": {
                "name": model.name,
                "n_dof": model.n_dof,
                "n_taxels": model.n_taxels,
                "skin": layout.name,
                "joint_names": list(model.joint_names),
                "q_min": model.q_min.tolist(),
                "q_max": model.q_max.tolist(),
                "qd_max": model.qd_max.tolist(),
            },
            "taxel_layout": {
                "name": layout.name,
                "file": f"tactic/robots/data/{Path(layout.path).name}",
                "sha256": hashlib.sha256(layout_bytes).hexdigest(),
                "content": json.loads(layout_bytes),
            },
            "camera": None,
            "control": {
                "dt_s": control_dt,
                "rate_hz": 1.0 / control_dt,
                "f_safe_N": f_safe,
                "action": "commanded joint velocity, rad/s, applied after the row's observation",
            },
            "image_size": None,
            "images": False,
            "row_keys": spec,
            "seed": 0,
            "versions": _versions(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        write_json_atomic(meta_path, meta)
    eps = scan_episodes(root)
    index = sum(1 for e in eps.values() if e["kind"] == "expert")
    name = episode_name("expert", index)
    success = bool(td.get(keys.SUCCESS)[-1].item())
    info = {
        "kind": "expert",
        "index": index,
        "seed": 0,
        "attempt": 0,
        "driver": "teleop",
        "success": success,
        "steps": int(td.batch_size[0]) - 1,
        **(info or {}),
    }
    path = write_episode(root, name, td, info)
    eps[name] = {**info, "name": name, "rows": int(td.batch_size[0])}
    write_index(root, eps)
    return path


__all__ = [
    "DynamixelExoskeleton",
    "ExoAlignment",
    "ExoConfig",
    "ExoReading",
    "SafetyConfig",
    "SafetyDecision",
    "SimulatedExoskeleton",
    "TeleopSafety",
    "Teleoperator",
    "episode_from_rows",
    "pair",
    "ticks_to_rad",
    "write_teleop_episode",
]
