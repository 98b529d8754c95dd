"""Who moves the arm during data collection: expert drivers and random play.

Every driver gets, at the start of an episode, the environment and a contact-permitting
joint-space path from :mod:`tactic.data.rrt` (start to goal), then maps each observation
TensorDict to a joint-velocity command (n_dof,) rad/s.

Registered drivers (:data:`DRIVERS`, ``make_driver(name, ...)``):

==============  ==========================================================================
tactic-k        privileged expert: a controller passed in (the collector's caller builds the
                TACTIC-K controller; full state: q, forces, goal)
track           expert: the planner's path tracked by a joint-velocity P-controller
random          random play: smoothed (Ornstein-Uhlenbeck) noise around a slow drift along
                the planner's path, i.e. exploratory motion that still progresses to the goal
==============  ==========================================================================

A new driver is a class with ``reset(env, path, rng)`` and ``__call__(td) -> command`` plus
one registration. Entry metadata tells the collector what to pass: ``kind`` (``"expert"`` or
``"random"``: which episodes it may drive), ``config`` (the :class:`CollectConfig
<tactic.data.presets.CollectConfig>` field given as ``cfg``) and ``controller`` (the name
of the registered controller that the caller of the collection builds and passes in as
``controller``; this module never imports the planners). Builders take any of ``cfg``,
``dt`` (s, control period) and ``controller``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.data.rrt import densify
from tactic.registry import Registry

DRIVERS: Registry = Registry("driver")


@dataclass
class TrackConfig:
    """Waypoint tracking by a joint-velocity P-controller."""

    kp: float = 3.0  # 1/s, u = kp (q_wp - q)
    speed: tuple[float, float] = (0.35, 0.7)  # rad/s, largest command (L2 norm), per episode
    waypoint_res: float = 0.05  # rad, waypoint spacing along the path (inf-norm)
    switch_tol: float = 0.08  # rad, advance to the next waypoint within this (inf-norm)
    lookahead: int = 2  # waypoints, the P target sits this far ahead of the nearest one
    # cruise: command the episode's speed toward the target (the P command rescaled to it)
    # instead of only capping the P command by it; without cruise kp times the target's lead
    # (a few waypoint spacings) bounds the speed, ~0.6 rad/s on the leading joint whatever
    # ``speed`` says. The last waypoint is always approached with the capped P command, so
    # the arm settles on the goal.
    cruise: bool = False
    qd_fraction: float = 1.0  # commands clipped per joint to qd_fraction * qd_max (<= 1)


@dataclass
class RandomPlayConfig:
    """Random play: OU noise around a reference that moves along the path to the goal."""

    drift_speed: tuple[float, float] = (0.1, 0.3)  # rad/s, reference speed along the path
    kp: float = 0.7  # 1/s, pull toward the reference (weak: the noise explores around it)
    pull_max: float = 0.8  # rad/s, largest pull (L2 norm over joints)
    noise_std: tuple[float, float] = (0.15, 0.4)  # rad/s, stationary OU std per joint
    noise_tau: float = 0.4  # s, OU correlation time (smoothness of the exploration)
    pause_prob: float = 0.2  # probability that an episode has a stretch without progress
    pause_seconds: float = 1.5  # s, length of that stretch
    qd_fraction: float = 1.0  # commands clipped per joint to qd_fraction * qd_max (<= 1)


def _limit(qd_max: np.ndarray, fraction: float) -> np.ndarray:
    """Per-joint command bound (n_dof,) rad/s: ``fraction * qd_max``, fraction in (0, 1]."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"qd_fraction must lie in (0, 1], got {fraction}")
    qd = np.asarray(qd_max, float)
    return qd if fraction == 1.0 else fraction * qd  # 1.0: the very array (bitwise as before)


@DRIVERS.register("track", kind="expert", config="track")
class PathTracker:
    """Track a joint-space path (K, n_dof) with a P-controller on a moving waypoint."""

    def __init__(self, cfg: TrackConfig | None = None, dt: float = 0.025) -> None:
        self.cfg = cfg or TrackConfig()
        self.dt = dt
        self.wp = np.zeros((0, 0))  # (K', n_dof) rad, set by reset
        self.i = 0

    def reset(self, env, path: np.ndarray, rng: np.random.Generator) -> None:
        self.wp = densify(np.asarray(path, float), self.cfg.waypoint_res)
        self.i = 0
        self.qd_max = _limit(env.qd_max, self.cfg.qd_fraction)
        self.speed = float(rng.uniform(*self.cfg.speed))

    def velocity(self, q: np.ndarray, speed: float | None = None) -> np.ndarray:
        """P command (n_dof,) rad/s toward the waypoint ahead of ``q`` (n_dof,) rad."""
        c = self.cfg
        # advance past waypoints reached or passed (never go back: progress along the path)
        dist = lambda j: np.abs(self.wp[j] - q).max()  # noqa: E731
        while self.i < len(self.wp) - 1 and (
            dist(self.i) < c.switch_tol or dist(self.i + 1) <= dist(self.i)
        ):
            self.i += 1
        j = min(self.i + c.lookahead, len(self.wp) - 1)
        u = c.kp * (self.wp[j] - q)
        vmax = self.speed if speed is None else speed
        n = np.linalg.norm(u)
        if n > vmax or (c.cruise and j < len(self.wp) - 1 and n > 0):
            u *= vmax / n
        return np.clip(u, -self.qd_max, self.qd_max)

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        q = td.get(keys.Q).double().numpy()
        return torch.as_tensor(self.velocity(q), dtype=torch.float32)


@DRIVERS.register(
    "tactic-k",
    description="privileged expert: the TACTIC-K controller, passed in (ignores the path)",
    kind="expert",
    controller="tactic-k",
)
class ControllerExpert:
    """A controller as a privileged expert (ignores the path).

    Args:
        controller: a ``Controller`` (``reset()``, ``__call__(td)`` writing ``keys.ACTION``),
            e.g. ``tactic.planners.controller.make_controller("tactic-k")``.
    """

    def __init__(self, controller) -> None:
        self.ctrl = controller

    def reset(self, env, path: np.ndarray, rng: np.random.Generator) -> None:
        self.ctrl.reset()
        # the planner samples with torch's global generator: seed it per episode
        torch.manual_seed(int(rng.integers(2**31)))

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        self.ctrl(td)
        return td.get(keys.ACTION).to(torch.float32)


class PathReference:
    """A point moving along a joint-space path (K, n_dof) by arc length (L2, rad)."""

    def __init__(self, path: np.ndarray, res: float = 0.02) -> None:
        self.q = densify(np.asarray(path, float), res)
        seg = np.linalg.norm(np.diff(self.q, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])  # (K',) arc length at each point

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (n_dof,) rad and unit tangent (n_dof,) at arc length ``s`` (clamped)."""
        s = float(np.clip(s, 0.0, self.length))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2))
        d = self.q[i + 1] - self.q[i]
        h = self.s[i + 1] - self.s[i]
        w = 0.0 if h <= 0 else (s - self.s[i]) / h
        return self.q[i] + w * d, d / h if h > 0 else np.zeros_like(d)


@DRIVERS.register("random", kind="random", config="random_play")
class RandomPlay:
    """Noisy joint-velocity commands that still progress along the path toward the goal.

    A reference ``r(t)`` moves along the planner's path at a per-episode speed ``v`` (it
    stops during an optional pause and at the goal); the command is

        u_t = v * tangent(t) + clip(kp (r(t) - q_t), pull_max) + n_t,

    with ``n_t`` an Ornstein-Uhlenbeck process per joint,
    ``n_{t+1} = a n_t + sigma sqrt(1 - a^2) eps``, ``a = exp(-dt / tau)``. The weak pull
    keeps the exploration around the path (per joint about ``sigma sqrt(tau / (kp (1 + kp
    tau)))`` rad), so episodes make progress while touching whatever the noise pushes into.
    """

    def __init__(self, cfg: RandomPlayConfig | None = None, dt: float = 0.025) -> None:
        self.cfg = cfg or RandomPlayConfig()
        self.dt = dt

    def reset(self, env, path: np.ndarray, rng: np.random.Generator) -> None:
        c = self.cfg
        self.rng = rng
        self.ref = PathReference(path)
        self.qd_max = _limit(env.qd_max, c.qd_fraction)
        self.drift = float(rng.uniform(*c.drift_speed))
        self.sigma = float(rng.uniform(*c.noise_std))
        self.a = float(np.exp(-self.dt / c.noise_tau))
        self.noise = rng.normal(0.0, self.sigma, len(self.qd_max))
        self.t = 0
        self.s = 0.0
        self.pause = None
        if rng.uniform() < c.pause_prob:
            start = int(rng.integers(0, 400))
            self.pause = (start, start + round(c.pause_seconds / self.dt))

    def __call__(self, td: TensorDictBase) -> torch.Tensor:
        c = self.cfg
        q = td.get(keys.Q).double().numpy()
        paused = self.pause is not None and self.pause[0] <= self.t < self.pause[1]
        v = 0.0 if paused or self.s >= self.ref.length else self.drift
        r, tangent = self.ref.at(self.s)
        pull = c.kp * (r - q)
        n = np.linalg.norm(pull)
        if n > c.pull_max:
            pull *= c.pull_max / n
        eps = self.rng.normal(0.0, 1.0, len(q))
        self.noise = self.a * self.noise + self.sigma * np.sqrt(1 - self.a**2) * eps
        self.t += 1
        self.s += v * self.dt
        u = np.clip(v * tangent + pull + self.noise, -self.qd_max, self.qd_max)
        return torch.as_tensor(u, dtype=torch.float32)


def make_driver(name: str, **kwargs):
    """Build a registered driver by name (strict: unknown names and options are errors).

    Raises:
        KeyError: for an unknown name, listing the registered ones.
        TypeError: for an option the driver does not take.
    """
    return DRIVERS.make(name, **kwargs)
