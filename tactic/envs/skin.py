"""Simulated tactile skin: MuJoCo contacts to per-taxel normal forces.

Why not MuJoCo ``touch`` sensors: a contact point lies midway through the penetration, i.e.
inside the link's surface, and can fall between thin sensor sites, so a touch sensor may read
zero for a real contact. Instead every contact between the arm and the scene is attributed to
a pad by geometry in the pad's own frame (tangent t1 along the link axis, t2, outward normal
n): the point must lie within the pad's square (plus a tangential tolerance) and within a
band around the pad plane (``depth_in`` below, ``depth_out`` above, for the penetration).
If several pads qualify, the one whose centre is nearest in the tangent plane wins. Contacts
that hit no pad are not sensed, the real skin's coverage limit; their total is reported so a
user can see how much force the skin missed.

Optional sensor realism (all off by default): white noise, a per-pad offset drawn at reset,
and the real driver's filtering (a running median, then a first-order low-pass).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import mujoco
import numpy as np

from tactic.robots import Robot


@dataclass
class SkinConfig:
    """Contact attribution and sensor realism."""

    tangent_tol: float = 0.004  # m, accepted beyond the pad edge
    depth_in: float = 0.02  # m, contact points this far inside the pad plane still count
    depth_out: float = 0.01  # m, and this far outside (the hull can sit proud of the pad)
    noise_std: float = 0.0  # N, white noise per reading
    offset_std: float = 0.0  # N, per-pad constant offset, redrawn at reset
    median_window: int = 1  # readings, 1 disables the median filter
    lowpass_alpha: float = 1.0  # y += alpha (x - y); 1 disables the low-pass


class ForceFilter:
    """The skin driver's filter: running median over ``window`` readings, then a low-pass.

    Args:
        n: channels.
        window: median window length (1 = off).
        alpha: low-pass gain in (0, 1] (1 = off).
    """

    def __init__(self, n: int, window: int = 1, alpha: float = 1.0) -> None:
        if window < 1 or not 0 < alpha <= 1:
            raise ValueError(f"need window >= 1 and 0 < alpha <= 1, got {window}, {alpha}")
        self.n, self.window, self.alpha = n, window, alpha
        self.reset()

    def reset(self) -> None:
        self._hist: deque[np.ndarray] = deque(maxlen=self.window)
        self._y: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self._hist.append(np.asarray(x, dtype=np.float64))
        med = np.median(np.stack(self._hist), axis=0) if self.window > 1 else self._hist[-1]
        self._y = med.copy() if self._y is None else self._y + self.alpha * (med - self._y)
        return self._y.copy()


class Skin:
    """Reads per-taxel normal forces (N) from a MuJoCo model and data.

    Args:
        model: compiled scene containing the robot's link bodies.
        robot: the robot whose :class:`~tactic.robots.TaxelLayout` defines the pads.
        robot_bodies: body ids that belong to the arm (contacts between two arm bodies are
            ignored; contacts with anything else are sensed).
        cfg: attribution tolerances and sensor realism.
        tool_contacts: ``(tool bodies, geoms)``: the contacts between a tool the arm carries
            (a sponge on the hand) and those scene geoms (the person it wipes) are the task's
            signal, not skin readings: the skin neither senses them nor counts them as
            unsensed (nor in :attr:`body_force`). The tool's other contacts (bumping the bed)
            are unsensed contacts like any other on a link no pad covers.

    Attributes:
        is_robot: (nbody,) bool, which bodies of ``model`` belong to the arm.
        unsensed: N, total normal force of the last reading that hit no pad.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot: Robot,
        robot_bodies: np.ndarray,
        cfg: SkinConfig,
        tool_contacts: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.cfg = cfg
        lay = robot.layout
        t1, t2 = lay.tangents()
        self.n = lay.n
        self.body = np.array([model.body(name).id for name in lay.links])  # (N_s,)
        self.centre = lay.positions.numpy()  # (N_s, 3), link frame
        self.frame = np.stack([t1.numpy(), t2.numpy(), lay.normals.numpy()], 1)  # (N_s, 3, 3)
        self.half = np.array(lay.pad_size) / 2
        self.is_robot = np.zeros(model.nbody, bool)
        self.is_robot[robot_bodies] = True
        self.is_tool = np.zeros(model.nbody, bool)  # (nbody,) a tool's bodies
        self.is_tool_target = np.zeros(model.ngeom, bool)  # (ngeom,) what the tool works on
        if tool_contacts is not None:
            self.is_tool[np.asarray(tool_contacts[0], dtype=np.int64)] = True
            self.is_tool_target[np.asarray(tool_contacts[1], dtype=np.int64)] = True
        self._pads_of_body = {int(b): np.flatnonzero(self.body == b) for b in np.unique(self.body)}
        self.filter = ForceFilter(self.n, cfg.median_window, cfg.lowpass_alpha)
        self._offset = np.zeros(self.n)
        self._force6 = np.zeros(6)
        self.unsensed = 0.0  # N, total normal force of the last read outside every pad
        # (nbody, 2) N, the last read's arm-vs-world normal force per arm body: sensed, unsensed
        self.body_force = np.zeros((model.nbody, 2))

    def reset(self, rng: np.random.Generator) -> None:
        self.filter.reset()
        self._offset = rng.normal(0.0, self.cfg.offset_std, self.n) if self.cfg.offset_std else 0
        self._offset = np.zeros(self.n) + self._offset

    def attribute(self, body: int, point_world: np.ndarray, data: mujoco.MjData) -> int:
        """The pad index hit by a contact at ``point_world`` on arm body ``body``, or -1."""
        pads = self._pads_of_body.get(int(body))
        if pads is None:
            return -1
        R, p = data.xmat[body].reshape(3, 3), data.xpos[body]
        local = R.T @ (point_world - p)  # (3,) in the link frame
        # coordinates of the point in each pad frame: (K, 3) = (t1, t2, n) components; the
        # frame's rows are t1, t2, n, so a component is a row times the offset
        rel = np.einsum("kij,kj->ki", self.frame[pads], local[None] - self.centre[pads])
        inside = (
            (np.abs(rel[:, 0]) <= self.half[0] + self.cfg.tangent_tol)
            & (np.abs(rel[:, 1]) <= self.half[1] + self.cfg.tangent_tol)
            & (rel[:, 2] >= -self.cfg.depth_in)
            & (rel[:, 2] <= self.cfg.depth_out)
        )
        if not inside.any():
            return -1
        dist = np.where(inside, np.hypot(rel[:, 0], rel[:, 1]), np.inf)
        return int(pads[np.argmin(dist)])

    def contact_forces(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Noise-free normal force per pad, (N_s,) N; sets :attr:`unsensed`."""
        forces = np.zeros(self.n)
        self.unsensed = 0.0
        self.body_force[:] = 0.0
        for i in range(data.ncon):
            con = data.contact[i]
            if con.exclude != 0 or con.efc_address < 0:
                continue
            b1, b2 = model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]
            r1, r2 = self.is_robot[b1], self.is_robot[b2]
            if r1 == r2:  # arm-arm or scene-scene
                continue
            body = b1 if r1 else b2
            if self._task_contact(con, body):
                continue
            mujoco.mj_contactForce(model, data, i, self._force6)
            fn = abs(self._force6[0])
            k = self.attribute(body, con.pos, data)
            if k >= 0:
                forces[k] += fn
            else:
                self.unsensed += fn
            self.body_force[body, int(k < 0)] += fn
        return forces

    def contacts(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every arm-vs-world contact (a tool's on its target excepted): position (K, 3) m,
        normal force (K,) N and the pad it is attributed to (K,), -1 for a contact on a link no
        pad covers (for pictures)."""
        pos, force, pad = [], [], []
        for i in range(data.ncon):
            con = data.contact[i]
            if con.exclude != 0 or con.efc_address < 0:
                continue
            b1, b2 = model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]
            r1, r2 = self.is_robot[b1], self.is_robot[b2]
            if r1 == r2 or self._task_contact(con, b1 if r1 else b2):
                continue
            mujoco.mj_contactForce(model, data, i, self._force6)
            pos.append(con.pos.copy())
            force.append(abs(self._force6[0]))
            pad.append(self.attribute(b1 if r1 else b2, con.pos, data))
        return (
            np.reshape(np.asarray(pos, dtype=np.float64), (-1, 3)),
            np.asarray(force, dtype=np.float64),
            np.asarray(pad, dtype=np.int64),
        )

    def _task_contact(self, con, arm_body: int) -> bool:
        """Whether contact ``con`` is a tool's on its target (the task's, not the skin's)."""
        return bool(
            self.is_tool[arm_body]
            and (self.is_tool_target[con.geom1] or self.is_tool_target[con.geom2])
        )

    def read(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Skin reading (N_s,) in N, float32: contact forces plus the configured realism."""
        f = self.contact_forces(model, data)
        if self.cfg.noise_std and rng is not None:
            f = f + rng.normal(0.0, self.cfg.noise_std, self.n)
        f = f + self._offset
        f = self.filter(f)
        # a force-sensing resistor cannot read a pull
        return np.clip(f, 0.0, None).astype(np.float32)


def contact_force_shares(body_force: np.ndarray, body_names: list[str]) -> dict:
    """Where the arm's contact force goes: the sensed share and per-link shares.

    Args:
        body_force: (..., nbody, 2) arm-vs-world normal contact force per body, N, split
            into (sensed by a pad, unsensed), e.g. :attr:`Skin.body_force` stacked over the
            steps of one or more episodes (leading dimensions are summed).
        body_names: name of each body, length nbody.

    Returns:
        ``total_force`` (N summed over all leading entries), ``sensed_fraction`` (share of
        it that landed on a pad; NaN without contact), and ``links``: per body that carried
        force, ``share`` (of the total) and ``sensed_fraction`` (of that body's force).

    Examples:
        >>> f = np.zeros((3, 2, 2)); f[:, 1] = [2.0, 6.0]
        >>> s = contact_force_shares(f, ["base", "hand"])
        >>> s["sensed_fraction"], s["links"]["hand"]["share"]
        (0.25, 1.0)
    """
    per_body = np.asarray(body_force, dtype=np.float64).reshape(-1, len(body_names), 2).sum(0)
    total = float(per_body.sum())
    links = {}
    for name, (sensed, unsensed) in zip(body_names, per_body, strict=True):
        if sensed + unsensed > 0:
            links[name] = {
                "share": float((sensed + unsensed) / total),
                "sensed_fraction": float(sensed / (sensed + unsensed)),
            }
    return {
        "total_force": total,
        "sensed_fraction": float(per_body[:, 0].sum() / total) if total > 0 else float("nan"),
        "links": links,
    }
