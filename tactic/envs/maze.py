"""The 3D Maze: reach a target end-effector pose through a field of vertical poles.

Layout distribution (per seed, all in the robot base frame, metres / radians):

- Poles: a 3 x 4 grid, rows at x = 0.30, 0.40, 0.50 and columns at y = -0.18, -0.06, 0.06,
  0.18, each pole jittered uniformly by +-``jitter`` in x and y; each pole is dropped
  (parked far away) with probability ``p_drop``. The gap between neighbouring poles (about
  0.08 m) is narrower than the Gen3's links (about 0.09 m across), so the arm must push
  between poles: whole-arm contact is needed for most layouts.
- Goal: a configuration ``q_goal = q_goal_nominal + U(-goal_spread, goal_spread)`` per joint
  that reaches over the field; the target pose is its forward kinematics (so it is always
  reachable and an IK solution is known). Poles that would cut deep into the arm at
  ``q_goal`` are pushed sideways until the penetration is below ``goal_clearance``, and
  poles touching the arm at ``q_start`` until it starts free of contact.
- Start: ``q_start = q_start_nominal + U(-start_spread, start_spread)`` with the hand on the
  near side of the field.
- Dynamic variant: the four poles nearest the field centre translate along y with a
  triangle wave of amplitude 3 cm at 1 cm/s (the paper's real maze), random phase per pole.

Episode end: success when the end-effector is within ``success_pos`` metres and
``success_rot`` radians (geodesic angle) of the target, or truncation after
``max_steps``. ``force_violation`` flags steps where any taxel reads more than ``f_safe``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tactic import keys
from tactic.envs.camera import Camera
from tactic.envs.control import ImpedanceConfig, JointImpedance
from tactic.envs.proximity import ProximityConfig, proximity_mask, radius_for_resolution
from tactic.envs.scene import (
    POLE_PREFIX,
    TAXEL_PREFIX,
    CameraConfig,
    SceneConfig,
    build_spec,
    index_scene,
)
from tactic.envs.skin import Skin, SkinConfig
from tactic.robots import Robot, load_robot

_D = math.pi / 180


@dataclass
class MazeConfig:
    """Everything that defines a Maze environment; the defaults are the benchmark task."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    skin: SkinConfig = field(default_factory=SkinConfig)
    control: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    proximity: ProximityConfig = field(default_factory=ProximityConfig)
    dynamic: bool = False  # move the four central poles
    images: bool = True  # render RGB-D, segmentation and the proximity mask each step
    control_dt: float = 0.025  # s, dt: 40 Hz commands
    max_steps: int = 1200  # 30 s episodes
    f_safe: float = 15.0  # N, F_safe: per-taxel safe force
    success_pos: float = 0.04  # m
    success_rot: float = 0.35  # rad (20 deg)
    pole_rows: tuple[float, ...] = (0.30, 0.40, 0.50)
    pole_cols: tuple[float, ...] = (-0.18, -0.06, 0.06, 0.18)
    jitter: float = 0.025  # m
    p_drop: float = 0.15
    q_start_nominal: tuple[float, ...] = (
        0.0,
        -20 * _D,
        180 * _D,
        -130 * _D,
        0.0,
        -30 * _D,
        90 * _D,
    )
    start_spread: float = 10 * _D
    q_goal_nominal: tuple[float, ...] = (0.0, 60 * _D, 180 * _D, -60 * _D, 0.0, -60 * _D, 90 * _D)
    goal_spread: float = 12 * _D
    goal_clearance: float = 0.01  # m, largest arm-pole penetration tolerated at q_goal
    dyn_amplitude: float = 0.03  # m
    dyn_speed: float = 0.01  # m/s


def _rot_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    return q


class MazeEnv(EnvBase):
    """3D Maze as a torchrl environment producing the keys of :mod:`tactic.keys`.

    Args:
        cfg: task configuration.
        seed: seed of the layout/start/goal stream (``set_seed`` re-seeds it).
        robot: a loaded robot (``load_robot("kinova3")`` when None).
        device: torch device of the produced tensors.

    Examples:
        >>> from tactic.envs import make
        >>> env = make("maze", seed=0, images=False)
        >>> td = env.rollout(3)
        >>> td["next", "observation", "tactile"].shape
        torch.Size([3, 22])
    """

    def __init__(
        self,
        cfg: MazeConfig | None = None,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.cfg = cfg = cfg or MazeConfig()
        self.robot = robot or load_robot("kinova3")
        self.model = build_spec(self.robot, cfg.scene).compile()
        self.data = mujoco.MjData(self.model)
        self.ix = index_scene(self.model, self.robot, cfg.scene.n_poles)
        self.n_sub = round(cfg.control_dt / self.model.opt.timestep)
        if abs(self.n_sub * self.model.opt.timestep - cfg.control_dt) > 1e-9:
            raise ValueError("control_dt must be a multiple of the physics timestep")
        act = self.model.actuator_trnid[:, 0]
        order = [
            int(np.flatnonzero(act == self.model.joint(j).id)[0]) for j in self.robot.joint_names
        ]
        self._act = np.array(order)
        self.controller = JointImpedance(cfg.control, self.model.actuator_ctrlrange[order, 1])
        self.skin = Skin(self.model, self.robot, self.ix.robot_bodies, cfg.skin)
        self._taxel_sites = np.array(
            [self.model.site(f"{TAXEL_PREFIX}{k}").id for k in range(self.robot.n_taxels)]
        )
        self._ee_body = self.model.body(self.robot.ee_link).id
        self.qd_max = self.robot.qd_max.numpy().copy()
        self.camera = None
        if cfg.images:
            c = cfg.scene.camera
            self.camera = Camera(self.model, self.ix.camera, c.height, c.width, self.ix.geom_class)
        self._radius = cfg.proximity.radius_px or radius_for_resolution(cfg.scene.camera.height)
        self._rng = np.random.default_rng(seed)
        self._steps = 0
        self.timings: dict[str, float] = {}  # ms of the last observation's render and mask
        self.goal_q = np.zeros(7)
        self.goal_pos = np.zeros(3)
        self.goal_rot = np.eye(3)
        self._dyn = np.zeros((0,), dtype=int)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        f32 = torch.float32
        n, ns = self.robot.n_dof, self.robot.n_taxels
        obs = {
            keys.TACTILE[1]: Unbounded(shape=(ns,), dtype=f32),
            keys.Q[1]: Unbounded(shape=(n,), dtype=f32),
            keys.QD[1]: Unbounded(shape=(n,), dtype=f32),
            keys.EE_POS[1]: Unbounded(shape=(3,), dtype=f32),
            keys.EE_QUAT[1]: Unbounded(shape=(4,), dtype=f32),
        }
        if self.camera is not None:
            h, w = self.camera.height, self.camera.width
            obs[keys.RGB[1]] = Bounded(0, 255, shape=(h, w, 3), dtype=torch.uint8)
            obs[keys.DEPTH[1]] = Unbounded(shape=(h, w), dtype=f32)
            obs[keys.SEGMENTATION[1]] = Bounded(0, 2, shape=(h, w), dtype=torch.int64)
            obs[keys.PROXIMITY[1]] = Bounded(0.0, 1.0, shape=(h, w), dtype=f32)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.observation_spec = Composite(
            {
                keys.OBS: Composite(obs),
                keys.GOAL: Composite(
                    {
                        keys.GOAL_POS[1]: Unbounded(shape=(3,), dtype=f32),
                        keys.GOAL_QUAT[1]: Unbounded(shape=(4,), dtype=f32),
                        keys.GOAL_Q[1]: Unbounded(shape=(n,), dtype=f32),
                    }
                ),
                keys.INFO: Composite(
                    {
                        keys.SUCCESS[1]: flag.clone(),
                        keys.FORCE_VIOLATION[1]: flag.clone(),
                        keys.ACTION_CLIPPED[1]: flag.clone(),
                        keys.GOAL_DIST[1]: Unbounded(shape=(1,), dtype=f32),
                        keys.UNSENSED_FORCE[1]: Unbounded(shape=(1,), dtype=f32),
                    }
                ),
            }
        )
        qd = torch.as_tensor(self.qd_max, dtype=f32)
        self.action_spec = Bounded(-qd, qd, shape=(n,), dtype=f32)
        self.reward_spec = Unbounded(shape=(1,), dtype=f32)
        self.done_spec = Composite(
            {k: flag.clone() for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)}
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ layout
    def _robot_pole_penetrations(self) -> list[tuple[int, float, np.ndarray]]:
        """(pole index, penetration m, normal pointing from arm to pole) per contact."""
        out = []
        pole_of_geom = {int(g): i for i, g in enumerate(self.ix.pole_geoms)}
        robot = set(self.ix.robot_bodies.tolist())
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = self.model.geom_bodyid[g1], self.model.geom_bodyid[g2]
            if g2 in pole_of_geom and b1 in robot:
                out.append((pole_of_geom[g2], -float(c.dist), np.array(c.frame[:3])))
            elif g1 in pole_of_geom and b2 in robot:
                out.append((pole_of_geom[g1], -float(c.dist), -np.array(c.frame[:3])))
        return out

    def _set_arm(self, q: np.ndarray) -> None:
        self.data.qpos[self.ix.robot_qpos] = q
        self.data.qvel[:] = 0
        mujoco.mj_forward(self.model, self.data)

    def sample_layout(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Draw pole bases (n_poles, 3), ``q_start`` (7,) and ``q_goal`` (7,)."""
        cfg = self.cfg
        grid = np.array([(x, y) for x in cfg.pole_rows for y in cfg.pole_cols])
        n = cfg.scene.n_poles
        if len(grid) != n:
            raise ValueError(f"pole grid has {len(grid)} cells but the scene has {n} poles")
        xy = grid + rng.uniform(-cfg.jitter, cfg.jitter, grid.shape)
        dropped = rng.uniform(size=n) < cfg.p_drop
        q_start = np.asarray(cfg.q_start_nominal) + rng.uniform(-1, 1, 7) * cfg.start_spread
        q_goal = np.asarray(cfg.q_goal_nominal) + rng.uniform(-1, 1, 7) * cfg.goal_spread
        lo, hi = self.robot.q_min.numpy(), self.robot.q_max.numpy()
        q_start, q_goal = np.clip(q_start, lo, hi), np.clip(q_goal, lo, hi)
        bases = np.column_stack([xy, np.zeros(n)])
        bases[dropped] = self._parking(np.flatnonzero(dropped))
        # clear the start (fully) and the goal (up to goal_clearance) configurations: push
        # poles that cut into the arm sideways, alternating until both hold
        limits = ((q_start, 0.0), (q_goal, cfg.goal_clearance))
        for _ in range(30):
            moved = False
            for q, clearance in limits:
                self._place_poles(bases)
                self._set_arm(q)
                worst: dict[int, tuple[float, np.ndarray]] = {}
                for i, pen, normal in self._robot_pole_penetrations():
                    if pen > clearance and pen > worst.get(i, (0.0, None))[0]:
                        worst[i] = (pen, normal)
                for i, (pen, normal) in worst.items():
                    d = normal[:2] / max(np.linalg.norm(normal[:2]), 1e-9)
                    bases[i, :2] += d * (pen - 0.5 * clearance + 0.002)
                    moved = True
            if not moved:
                break
        return {"poles": bases, "q_start": q_start, "q_goal": q_goal, "dropped": dropped}

    def _parking(self, idx: np.ndarray) -> np.ndarray:
        return np.column_stack([-1.5 - 0.1 * idx, 1.5 + 0 * idx, 0 * idx]).astype(float)

    def _place_poles(self, bases: np.ndarray) -> None:
        self.data.mocap_pos[self.ix.pole_mocap] = bases
        self.data.qpos[self.ix.pole_qpos.reshape(-1)] = 0
        self.data.qvel[self.ix.pole_dof.reshape(-1)] = 0

    # ------------------------------------------------------------------ torchrl
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        layout = self.sample_layout(self._rng)
        self.layout = layout
        mujoco.mj_resetData(self.model, self.data)
        self._place_poles(layout["poles"])
        self._pole_home = layout["poles"].copy()
        self.goal_q = layout["q_goal"]
        q = torch.as_tensor(self.goal_q)
        p, R = self.robot.ee_pose(q)
        self.goal_pos, self.goal_rot = p.numpy(), R.numpy()
        self.data.site_xpos[self.ix.goal_site] = self.goal_pos
        self.model.site_pos[self.ix.goal_site] = self.goal_pos
        self._set_arm(layout["q_start"])
        self.controller.reset(layout["q_start"])
        self.skin.reset(self._rng)
        self._steps = 0
        self._time = 0.0
        if self.cfg.dynamic:
            live = np.flatnonzero(~layout["dropped"])
            centre = np.array([np.mean(self.cfg.pole_rows), 0.0])
            dist = np.linalg.norm(layout["poles"][live, :2] - centre, axis=1)
            self._dyn = live[np.argsort(dist)[:4]]
            self._dyn_phase = self._rng.uniform(0, 1, len(self._dyn))
            self._move_dynamic_poles()
            mujoco.mj_forward(self.model, self.data)
        td = self._observe(clipped=False)
        td.update(self._done_flags(False, False))
        return td

    def _move_dynamic_poles(self) -> None:
        if not len(self._dyn):
            return
        A, v = self.cfg.dyn_amplitude, self.cfg.dyn_speed
        period = 4 * A / v
        s = (self._time / period + self._dyn_phase) % 1.0  # triangle wave in [-A, A]
        tri = A * (4 * np.abs(s - 0.5) - 1)
        pos = self._pole_home[self._dyn].copy()
        pos[:, 1] += tri
        self.data.mocap_pos[self.ix.pole_mocap[self._dyn]] = pos

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        u = tensordict.get(keys.ACTION).detach().cpu().double().numpy().reshape(-1)
        if u.shape != (self.robot.n_dof,):
            raise ValueError(f"action must have {self.robot.n_dof} entries, got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action contains NaN or inf: {u}; the simulation was not stepped")
        clipped = bool(np.any(np.abs(u) > self.qd_max))
        u = np.clip(u, -self.qd_max, self.qd_max)
        m, d, ix = self.model, self.data, self.ix
        dt = m.opt.timestep
        for _ in range(self.n_sub):
            tau = self.controller.torque(d.qpos[ix.robot_qpos], d.qvel[ix.robot_dof], u, dt)
            d.ctrl[self._act] = tau
            self._move_dynamic_poles()
            mujoco.mj_step(m, d)
            self._time += dt
        self._steps += 1
        td = self._observe(clipped=clipped)
        success = bool(td.get(keys.SUCCESS).item())
        truncated = self._steps >= self.cfg.max_steps and not success
        td.update(self._done_flags(success, truncated))
        td.set(keys.REWARD, -td.get(keys.GOAL_DIST).clone())
        return td

    def _done_flags(self, terminated: bool, truncated: bool) -> dict:
        t = lambda b: torch.tensor([b], dtype=torch.bool, device=self.device)  # noqa: E731
        return {
            keys.DONE: t(terminated or truncated),
            keys.TERMINATED: t(terminated),
            keys.TRUNCATED: t(truncated),
        }

    # ------------------------------------------------------------------ observation
    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current end-effector position (3,) and rotation (3, 3) from the simulator."""
        b = self._ee_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    def goal_error(self) -> tuple[float, float]:
        """(position error m, rotation error rad) of the end-effector to the target."""
        p, R = self.ee_pose()
        return float(np.linalg.norm(p - self.goal_pos)), _rot_angle(R, self.goal_rot)

    def _observe(self, clipped: bool) -> TensorDictBase:
        m, d, ix = self.model, self.data, self.ix
        forces = self.skin.read(m, d, self._rng)
        p, R = self.ee_pose()
        dp, dr = self.goal_error()
        success = dp <= self.cfg.success_pos and dr <= self.cfg.success_rot
        f32 = torch.float32
        t = lambda x, dt=f32: torch.as_tensor(np.asarray(x), dtype=dt, device=self.device)  # noqa: E731
        obs = {
            keys.TACTILE[1]: t(forces),
            keys.Q[1]: t(d.qpos[ix.robot_qpos]),
            keys.QD[1]: t(d.qvel[ix.robot_dof]),
            keys.EE_POS[1]: t(p),
            keys.EE_QUAT[1]: t(_mat_to_quat(R)),
        }
        if self.camera is not None:
            t0 = time.perf_counter()
            img = self.camera.render(d)
            t1 = time.perf_counter()
            T = self.camera.extrinsic(d)
            taxels_cam = (d.site_xpos[self._taxel_sites] - T[:3, 3]) @ T[:3, :3]
            prox = proximity_mask(
                img["depth"],
                img["segmentation"],
                self.camera.K,
                taxels_cam,
                forces,
                d_max=self.cfg.proximity.d_max,
                f_min=self.cfg.proximity.f_min,
                radius_px=self._radius,
            )
            self.timings = {
                "render_ms": (t1 - t0) * 1e3,
                "mask_ms": (time.perf_counter() - t1) * 1e3,
            }
            obs[keys.RGB[1]] = t(img["rgb"], torch.uint8)
            obs[keys.DEPTH[1]] = t(img["depth"])
            obs[keys.SEGMENTATION[1]] = t(img["segmentation"], torch.int64)
            obs[keys.PROXIMITY[1]] = t(prox)
        b = lambda x: torch.tensor([bool(x)], device=self.device)  # noqa: E731
        return TensorDict(
            {
                keys.OBS: obs,
                keys.GOAL: {
                    keys.GOAL_POS[1]: t(self.goal_pos),
                    keys.GOAL_QUAT[1]: t(_mat_to_quat(self.goal_rot)),
                    keys.GOAL_Q[1]: t(self.goal_q),
                },
                keys.INFO: {
                    keys.SUCCESS[1]: b(success),
                    keys.FORCE_VIOLATION[1]: b(forces.max() > self.cfg.f_safe),
                    keys.ACTION_CLIPPED[1]: b(clipped),
                    keys.GOAL_DIST[1]: t([dp]),
                    keys.UNSENSED_FORCE[1]: t([self.skin.unsensed]),
                },
            },
            batch_size=[],
            device=self.device,
        )

    # ------------------------------------------------------------------ helpers
    def goal_observation(self) -> TensorDictBase:
        """The observation the robot would have at the goal (for the latent goal cost).

        Returns a TensorDict holding the ``keys.OBS`` entries (same keys as a step's).

        Formed like any observation: the arm is placed at ``q_goal`` in the current layout
        (poles at rest, joint velocities zero), the scene is rendered and the skin read
        (resting contacts included), then the simulator state is restored exactly.
        """
        m, d = self.model, self.data
        saved = copy.copy(d)  # MjData supports copy: a full snapshot of the state
        self._place_poles(self._pole_home)
        self._set_arm(self.goal_q)
        filt = self.skin.filter
        self.skin.filter = type(filt)(filt.n, 1, 1.0)  # one clean reading, no filter state
        td = self._observe(clipped=False)
        self.skin.filter = filt
        d.qpos[:], d.qvel[:], d.act[:] = saved.qpos, saved.qvel, saved.act
        d.mocap_pos[:], d.mocap_quat[:] = saved.mocap_pos, saved.mocap_quat
        d.ctrl[:], d.time = saved.ctrl, saved.time
        d.qacc_warmstart[:] = saved.qacc_warmstart
        mujoco.mj_forward(m, d)
        return td.select(keys.OBS)

    def straight_line_collides(self, n_points: int = 60) -> bool:
        """Whether joint-space interpolation from the start to ``q_goal`` hits a pole.

        A measurable proxy for "the maze needs whole-arm contact" (uses the current layout;
        restores the simulator state afterwards).
        """
        saved = (self.data.qpos.copy(), self.data.qvel.copy(), self.data.mocap_pos.copy())
        self._place_poles(self._pole_home)
        hit = False
        for s in np.linspace(0, 1, n_points):
            self._set_arm((1 - s) * self.layout["q_start"] + s * self.goal_q)
            if any(pen > 0 for _, pen, _ in self._robot_pole_penetrations()):
                hit = True
                break
        self.data.qpos[:], self.data.qvel[:], self.data.mocap_pos[:] = saved
        mujoco.mj_forward(self.model, self.data)
        return hit

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self.camera is not None:
            self.camera.close()
            self.camera = None
        super().close(raise_if_closed=raise_if_closed)


def make_maze(
    seed: int = 0,
    dynamic: bool = False,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    device: str | torch.device = "cpu",
    **overrides,
) -> MazeEnv:
    """Build a :class:`MazeEnv`; ``overrides`` set :class:`MazeConfig` fields by name."""
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    cam = CameraConfig(height=h, width=w)
    cfg = MazeConfig(scene=SceneConfig(camera=cam), dynamic=dynamic, images=images)
    for name, value in overrides.items():
        if not hasattr(cfg, name):
            raise TypeError(f"unknown Maze option {name!r}")
        setattr(cfg, name, value)
    return MazeEnv(cfg, seed=seed, device=device)


__all__ = ["MazeConfig", "MazeEnv", "make_maze", "POLE_PREFIX"]
