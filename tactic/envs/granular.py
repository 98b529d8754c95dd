"""Granular manipulation: a Panda pushes small spheres on a table into a target pile.

The paper's fourth simulated task (Granular; its hybrid experiment B2): "an xArm manipulates
particles on a tabletop and must transform an initial distribution into a target pile
configuration", simulated there in FleX. Here the arm is robosuite's Panda (the same robot
and table as Tabletop Reach, :mod:`tactic.envs.reach`), not an xArm, and the particles are
MuJoCo spheres.

Scene (attached to the arm's scene, :mod:`tactic.envs.scene`):

- the Panda (``load_robot("panda")``, no gripper) on the table of Tabletop Reach (the base
  plane z = 0, :func:`tactic.envs.reach.add_table`);
- a **pusher** on the hand: a short handle along the hand's z axis and a flat paddle at its
  end, ``paddle_size`` (width along the hand's x axis, thickness along its y axis, height).
  With the hand pointing down, the paddle's faces push along the hand's y axis. It is part
  of the arm (segmented as ``keys.ROBOT``); its contacts with the particles are the task's
  signal (:meth:`GranularEnv.tool_contacts`), not skin readings, as Bed Bathing's sponge;
- ``n_particles`` free spheres of radius ``particle_radius`` and mass ``particle_mass``
  (segmented as ``keys.OBJECT``), colliding with each other, the table and the arm. They
  resist rolling through damping of their rotational degrees of freedom
  (``roll_damping``), a cheap stand-in for sand-like rolling friction (``condim=6`` costs a
  third more per step);
- a top-down RGB-D observation camera over the workspace, and translucent target markers
  (one visual site per target particle, group 4: hidden from the observation camera).

Layout (:meth:`GranularEnv.sample_layout`; parameters in docs/tasks.md): the particles start
on sites of a hexagonal lattice (spacing ``lattice_spacing`` particle diameters) inside the
``workspace_x`` x ``workspace_y`` rectangle, drawn without replacement with probability
proportional to a mixture of ``U{n_blobs}`` isotropic Gaussian blobs (centres uniform in the
workspace, standard deviations ``U(blob_std)``); the target pile is the ``n_particles``
lattice sites nearest to a centre drawn uniformly in ``target_x`` x ``target_y`` at least
``min_target_shift`` from the particles' centroid and ``min_initial_chamfer`` from the
particles in Chamfer distance: a round, densely packed single layer.

Goal entries: the target pile ``keys.GOAL_PARTICLES`` (N, 3) m, and, as every arm task, an
end-effector pose with a joint configuration reaching it (``keys.GOAL_POS``,
``keys.GOAL_QUAT``, ``keys.GOAL_Q``): the hand pointing down over the pile's centre at
``hover_height`` (what the kinematics-based goal cost of the hybrid planner uses).
``keys.PARTICLES`` (N, 3) m, the spheres' centres, is a per-step info entry (privileged
state for the metrics, not an observation). ``keys.GOAL_DIST`` is the Chamfer
distance (:func:`tactic.eval.metrics.chamfer_distance`, unsquared, metres) from the particles
to the target pile; success when it is at most ``success_chamfer``; truncation after
``max_steps``.

The task is :class:`GranularEnv`, the hooks of :class:`~tactic.envs.arm.ArmEnv`; registered
as ``"granular"``. Its data drivers (scripted pushes toward the pile, random pushes) are in
:mod:`tactic.data.push`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import mujoco
import numpy as np
import torch
from torchrl.data import Unbounded

from tactic import keys
from tactic.envs.arm import ENVS, ArmConfig, ArmEnv, PoseGoalMixin
from tactic.envs.reach import _DOWN, add_table, solve_ik
from tactic.envs.scene import ArmIndex, CameraConfig, SceneConfig, add_hand_tool
from tactic.eval.metrics import chamfer_distance_np
from tactic.robots import Robot

PUSHER = "pusher"
PADDLE = "pusher_paddle"
PARTICLE_PREFIX = "particle"
TARGET_PREFIX = "pile_target"
_PARTICLE_RGBA = (0.12, 0.3, 0.85, 1.0)  # blue on the tan table: contrast for the camera
_PADDLE_RGBA = (0.85, 0.2, 0.15, 1.0)
_METAL_RGBA = (0.6, 0.6, 0.62, 1.0)
# the observation camera: straight down over the workspace's centre
TOP_CAMERA = dict(pos=(0.52, 0.0, 1.25), fovy=34.0)


@dataclass
class GranularSceneConfig(SceneConfig):
    """The arm's scene plus the table, the pusher and the particles."""

    camera: CameraConfig = field(default_factory=lambda: CameraConfig(**TOP_CAMERA))
    table_x: tuple[float, float] = (-0.3, 1.0)  # m, extent of the table top along x
    table_y: tuple[float, float] = (-0.75, 0.75)  # m, and along y
    n_particles: int = 200  # spheres
    particle_radius: float = 0.01  # m
    particle_mass: float = 0.004  # kg
    particle_friction: float = 0.5  # sliding friction (with each other, the table, the arm)
    roll_damping: float = 2e-5  # N m s / rad, on each sphere's rotational dofs
    solver: str = "CG"  # MuJoCo constraint solver: "CG" or "Newton" (docs/benchmarks.md)
    handle_length: float = 0.06  # m, hand frame to the paddle's top along the hand's z axis
    paddle_size: tuple[float, float, float] = (0.10, 0.012, 0.03)  # m, width, thickness, height


@dataclass
class GranularConfig(ArmConfig):
    """Everything that defines a Granular environment; the defaults are the benchmark task."""

    scene: GranularSceneConfig = field(default_factory=GranularSceneConfig)
    robot: str = "panda"
    skin_layout: str | None = "sim"  # the simulated skin over every link of the Panda
    max_steps: int = 1200  # 30 s episodes
    checkpoints: str | None = "granular"  # subfolder of the models trained on this task
    # m, Chamfer distance (unsquared) of particles to the target pile counted as success;
    # chosen from measured scripted pushes (docs/tasks.md "Granular")
    success_chamfer: float = 0.03
    workspace_x: tuple[float, float] = (0.32, 0.72)  # m, where particles start
    workspace_y: tuple[float, float] = (-0.28, 0.28)  # m
    lattice_spacing: float = 1.05  # particle diameters between lattice neighbours
    n_blobs: tuple[int, int] = (1, 3)  # Gaussian blobs of the initial distribution (inclusive)
    blob_std: tuple[float, float] = (0.03, 0.08)  # m, a blob's standard deviation
    target_x: tuple[float, float] = (0.42, 0.62)  # m, range of the target pile's centre
    target_y: tuple[float, float] = (-0.15, 0.15)  # m
    min_target_shift: float = 0.12  # m, pile centre to the initial centroid, at least
    # m, Chamfer distance of the initial particles to the pile, at least: 1.5 success_chamfer,
    # so that doing nothing never succeeds
    min_initial_chamfer: float = 0.045
    push_height: float = 0.004  # m, paddle bottom above the table while pushing
    hover_height: float = 0.08  # m, paddle bottom above the table when moving over particles
    max_layout_tries: int = 100


def add_pusher(spec: mujoco.MjSpec, robot: Robot, cfg: GranularSceneConfig) -> None:
    """The handle and the flat paddle along the hand's z axis (gravity-compensated)."""
    add_hand_tool(spec, robot, PUSHER, PADDLE, cfg.paddle_size, cfg.handle_length, head_mass=0.05,
                  friction=cfg.particle_friction, handle_rgba=_METAL_RGBA,
                  head_rgba=_PADDLE_RGBA)  # fmt: skip


def tool_length(cfg: GranularSceneConfig) -> float:
    """m, from the hand frame to the paddle's bottom edge along the hand's z axis."""
    return cfg.handle_length + cfg.paddle_size[2]


def add_particles(spec: mujoco.MjSpec, cfg: GranularSceneConfig) -> None:
    """``n_particles`` free spheres (placed at reset) and the target markers."""
    r = cfg.particle_radius
    for i in range(cfg.n_particles):
        body = spec.worldbody.add_body(name=f"{PARTICLE_PREFIX}{i}", pos=[0.0, 0.0, r])
        body.add_freejoint()
        # contype 1 / conaffinity 1: the spheres touch each other, the table and the arm
        body.add_geom(name=f"{PARTICLE_PREFIX}{i}_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      size=[r, 0, 0], mass=cfg.particle_mass, rgba=list(_PARTICLE_RGBA),
                      condim=3, contype=1, conaffinity=1,
                      friction=[cfg.particle_friction, 0.005, 0.0001])  # fmt: skip
        spec.worldbody.add_site(name=f"{TARGET_PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                size=[r, 0, 0], rgba=[0.1, 0.9, 0.2, 0.35], group=4)  # fmt: skip


def hex_lattice(x: tuple[float, float], y: tuple[float, float], spacing: float) -> np.ndarray:
    """Sites (K, 2) m of a hexagonal lattice with neighbour distance ``spacing`` in a box."""
    dy = spacing * math.sqrt(3) / 2
    rows = []
    for j, yy in enumerate(np.arange(y[0], y[1] + 1e-9, dy)):
        xs = np.arange(x[0] + (spacing / 2 if j % 2 else 0.0), x[1] + 1e-9, spacing)
        rows.append(np.column_stack([xs, np.full_like(xs, yy)]))
    return np.concatenate(rows)


def pile_radius(n: int, radius: float, spacing: float = 1.05) -> float:
    """m, the radius of a round single-layer pile of ``n`` spheres packed on a hexagonal
    lattice of ``spacing`` diameters (area per site ``sqrt(3)/2 (2 r spacing)^2``)."""
    a = math.sqrt(3) / 2 * (2 * radius * spacing) ** 2
    return math.sqrt(n * a / math.pi)


@dataclass
class GranularIndex(ArmIndex):
    """The arm's ids plus the particles' and the pusher's."""

    particle_qpos: np.ndarray  # (N,) qpos address of each sphere's free joint
    particle_dof: np.ndarray  # (N,) dof address of each sphere's free joint
    particle_geoms: np.ndarray  # (N,) geom ids
    particle_bodies: np.ndarray  # (N,) body ids
    target_sites: np.ndarray  # (N,) site ids of the target markers
    pusher_body: int


class GranularEnv(PoseGoalMixin, ArmEnv):
    """Granular manipulation as a torchrl environment producing the keys of :mod:`tactic.keys`.

    Args:
        cfg: task configuration.
        seed: seed of the layout stream (``set_seed`` re-seeds it).
        robot: a loaded robot (``load_robot(cfg.robot, skin=cfg.skin_layout)`` when None).
        device: torch device of the produced tensors.

    Attributes (besides :class:`~tactic.envs.arm.ArmEnv`'s): ``target`` (N, 3) m, the
    target pile; ``target_centre`` (3,) m, its centre on the table; ``goal_q`` (n,),
    ``goal_pos`` (3,) and ``goal_rot`` (3, 3), the hand over the pile.

    Examples:
        >>> from tactic.envs import make
        >>> env = make("granular", seed=0, images=False, n_particles=50)
        >>> td = env.rollout(2)
        >>> td["next", "info", "particles"].shape
        torch.Size([2, 50, 3])
        >>> env.task.robot, env.task.n_dof, env.task.max_steps
        ('panda', 7, 1200)
    """

    cfg: GranularConfig
    ix: GranularIndex
    task_name = "granular"
    # the data collection's drivers for this task (tactic.data.push): no joint-space path
    collect_drivers: ClassVar[dict[str, str]] = {"expert": "push", "random": "random-push"}
    view_camera: ClassVar[dict[str, Any]] = dict(
        lookat=(0.5, 0.0, 0.05), distance=1.3, azimuth=180.0, elevation=-55.0
    )

    def __init__(
        self,
        cfg: GranularConfig | None = None,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        cfg = cfg or GranularConfig()
        super().__init__(cfg, seed=seed, robot=robot, device=device)
        n, r = self.cfg.scene.n_particles, self.cfg.scene.particle_radius
        self.target = np.zeros((n, 3))
        self.target[:, 2] = r
        self.target_centre = np.zeros(3)
        self.goal_q = np.asarray(self.robot.q_home, dtype=np.float64)
        self.goal_pos = np.zeros(3)
        self.goal_rot = _DOWN.copy()
        self._lattice = hex_lattice(cfg.workspace_x, cfg.workspace_y, self.spacing)
        if len(self._lattice) < n:
            raise ValueError(f"the workspace holds {len(self._lattice)} lattice sites, fewer "
                             f"than n_particles={n}; widen workspace_x/workspace_y")  # fmt: skip

    @property
    def spacing(self) -> float:
        """m, distance between neighbouring lattice sites."""
        return 2 * self.cfg.scene.particle_radius * self.cfg.lattice_spacing

    @property
    def n_particles(self) -> int:
        return self.cfg.scene.n_particles

    # ------------------------------------------------------------------ scene hooks
    def add_props(self, spec: mujoco.MjSpec) -> None:
        spec.modelname = "tactic_granular"
        sc = self.cfg.scene
        solvers = {"Newton": mujoco.mjtSolver.mjSOL_NEWTON, "CG": mujoco.mjtSolver.mjSOL_CG}
        if sc.solver not in solvers:
            raise ValueError(f"unknown solver {sc.solver!r}; known: {sorted(solvers)}")
        spec.option.solver = solvers[sc.solver]
        # coarser sphere meshes for the renderer: 200 spheres at MuJoCo's 28 x 16 facets cost
        # a third of the render time, invisible at the observation's 64 x 64 (docs/benchmarks.md)
        spec.visual.quality.numslices = 12
        spec.visual.quality.numstacks = 8
        add_table(spec, sc)
        add_pusher(spec, self.robot, sc)
        add_particles(spec, sc)

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        return np.array([model.geom(f"{PARTICLE_PREFIX}{i}_geom").id
                         for i in range(self.cfg.scene.n_particles)])  # fmt: skip

    def tool_contacts(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """The pusher on the particles: the task's pushing, not a skin reading."""
        return np.array([model.body(PUSHER).id]), self.object_geoms(model)

    def index_scene(self, model: mujoco.MjModel) -> GranularIndex:
        arm = super().index_scene(model)
        n = self.cfg.scene.n_particles
        bodies = np.array([model.body(f"{PARTICLE_PREFIX}{i}").id for i in range(n)])
        jnt = model.body_jntadr[bodies]
        sc = self.cfg.scene
        for d in model.jnt_dofadr[jnt]:  # rolling resistance: damp the rotational dofs
            model.dof_damping[d + 3 : d + 6] = sc.roll_damping
        return GranularIndex(
            **vars(arm),
            particle_qpos=model.jnt_qposadr[jnt].copy(),
            particle_dof=model.jnt_dofadr[jnt].copy(),
            particle_geoms=self.object_geoms(model),
            particle_bodies=bodies,
            target_sites=np.array([model.site(f"{TARGET_PREFIX}{i}").id for i in range(n)]),
            pusher_body=model.body(PUSHER).id,
        )

    # ------------------------------------------------------------------ particles
    def particle_positions(self) -> np.ndarray:
        """Centres (N, 3) m of the spheres in the simulator's current state."""
        a = self.ix.particle_qpos
        return self.data.qpos[a[:, None] + np.arange(3)].copy()

    def set_particles(self, pos: np.ndarray) -> None:
        """Put the spheres at ``pos`` (N, 3) m, unrotated and at rest (call before mj_forward)."""
        q, d = self.ix.particle_qpos, self.data
        d.qpos[q[:, None] + np.arange(3)] = pos
        d.qpos[q[:, None] + np.arange(3, 7)] = [1.0, 0.0, 0.0, 0.0]
        d.qvel[self.ix.particle_dof[:, None] + np.arange(6)] = 0.0

    # ------------------------------------------------------------------ layout
    def sample_layout(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Draw the initial particle positions, the target pile and the goal configuration.

        1. ``k ~ U{n_blobs}`` blob centres uniform in the workspace, standard deviations
           ``U(blob_std)``, equal weights; ``n_particles`` lattice sites drawn without
           replacement with probability proportional to the mixture's density there.
        2. The pile centre uniform in ``target_x`` x ``target_y``, redrawn (up to
           ``max_layout_tries``) until it is ``min_target_shift`` from the particles'
           centroid and the pile, the ``n_particles`` sites of a lattice around it nearest to
           it, is at least ``min_initial_chamfer`` from the particles (Chamfer distance).
        3. The goal configuration: IK of the hand pointing down over the pile's centre, the
           paddle's bottom ``hover_height`` above the table.
        """
        c, n, r = self.cfg, self.n_particles, self.cfg.scene.particle_radius
        sites = self._lattice
        k = int(rng.integers(c.n_blobs[0], c.n_blobs[1] + 1))
        centres = np.column_stack([rng.uniform(*c.workspace_x, k), rng.uniform(*c.workspace_y, k)])
        std = rng.uniform(*c.blob_std, k)
        d2 = ((sites[:, None, :] - centres[None]) ** 2).sum(-1)  # (K, k)
        dens = (np.exp(-0.5 * d2 / std**2) / std**2).sum(1) + 1e-12
        pick = rng.choice(len(sites), n, replace=False, p=dens / dens.sum())
        start = np.column_stack([sites[pick], np.full(n, r)])
        centroid = start[:, :2].mean(0)
        for _ in range(c.max_layout_tries):
            tc = np.array([rng.uniform(*c.target_x), rng.uniform(*c.target_y)])
            if np.linalg.norm(tc - centroid) < c.min_target_shift:
                continue
            target = self.pile(tc)
            if chamfer_distance_np(start, target) >= c.min_initial_chamfer:
                break
        else:
            raise RuntimeError(f"no pile {c.min_target_shift} m and a Chamfer distance of "
                               f"{c.min_initial_chamfer} m from the particles in "
                               f"{c.max_layout_tries} draws; check GranularConfig")  # fmt: skip
        q_goal = self.hand_over(np.array([tc[0], tc[1]]), c.hover_height)
        return dict(q_start=np.asarray(self.robot.q_home, dtype=np.float64), q_goal=q_goal,
                    particles_start=start, target=target, target_centre=np.array([*tc, 0.0]),
                    blob_centres=centres, blob_std=std)  # fmt: skip

    def pile(self, centre: np.ndarray) -> np.ndarray:
        """The target pile (N, 3) m around ``centre`` (2,) m: the N nearest sites of a
        hexagonal lattice through it, sphere centres on the table."""
        n, s = self.n_particles, self.spacing
        R = pile_radius(n, self.cfg.scene.particle_radius, self.cfg.lattice_spacing) + 3 * s
        grid = hex_lattice((-R, R), (-R, R), s)
        grid -= grid[np.argmin((grid**2).sum(1))]  # a site at the centre
        near = grid[np.argsort((grid**2).sum(1), kind="stable")[:n]]
        return np.column_stack([near + centre, np.full(n, self.cfg.scene.particle_radius)])

    def hand_pose(self, xy: np.ndarray, height: float, yaw: float = 0.0) -> tuple:
        """The hand's pose ``(p (3,), R (3, 3))`` with the paddle's bottom centre at ``xy``
        (2,) m, ``height`` m above the table, pointing down, turned ``yaw`` rad about z
        (yaw 0: the paddle pushes along the base's y axis)."""
        R = _rz(yaw) @ _DOWN
        L = tool_length(self.cfg.scene)
        p = np.array([xy[0], xy[1], height]) - R[:, 2] * L
        return p, R

    def hand_over(self, xy: np.ndarray, height: float, yaw: float = 0.0) -> np.ndarray:
        """A configuration (n,) rad with the paddle over ``xy`` (see :meth:`hand_pose`),
        solved by damped least squares from the home posture turned toward ``xy``."""
        p, R = self.hand_pose(xy, height, yaw)
        seed = np.asarray(self.robot.q_home, dtype=np.float64)[None].copy()
        seed[0, 0] = math.atan2(xy[1], xy[0])
        q, dp, dr = solve_ik(self.robot, seed, p, R)
        if dp[0] > 2e-3 or dr[0] > 0.02:
            raise RuntimeError(f"no IK solution for the hand over {xy} (error {dp[0]:.3g} m)")
        return q[0]

    # ------------------------------------------------------------------ episode hooks
    def sample_initial_state(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return self.sample_layout(rng)

    def apply_initial_state(self, state: dict[str, np.ndarray]) -> None:
        self.set_particles(state["particles_start"])
        self.target = np.asarray(state["target"], dtype=np.float64).copy()
        self.target_centre = np.asarray(state["target_centre"], dtype=np.float64).copy()
        self.model.site_pos[self.ix.target_sites] = self.target
        self.goal_q = np.asarray(state["q_goal"], dtype=np.float64)
        p, R = self.robot.ee_pose(torch.as_tensor(self.goal_q))
        self.goal_pos, self.goal_rot = p.numpy(), R.numpy()

    # ------------------------------------------------------------------ goal hooks
    def goal_spec(self) -> dict:
        n = self.n_particles
        return {**super().goal_spec(),
                keys.GOAL_PARTICLES: Unbounded(shape=(n, 3), dtype=torch.float32)}  # fmt: skip

    def goal_entries(self) -> dict:
        return {**super().goal_entries(), keys.GOAL_PARTICLES: self.target}

    def info_spec(self) -> dict:
        n = self.n_particles
        return {keys.PARTICLES: Unbounded(shape=(n, 3), dtype=torch.float32)}

    def info_entries(self) -> dict:
        return {keys.PARTICLES: self.particle_positions()}

    def chamfer(self) -> float:
        """m, the Chamfer distance of the particles to the target pile (unsquared)."""
        return float(chamfer_distance_np(self.particle_positions(), self.target))

    def evaluate(self) -> tuple[bool, float]:
        d = self.chamfer()
        return d <= self.cfg.success_chamfer, d

    def goal_marker(self) -> tuple[np.ndarray, float]:
        c = self.cfg
        return self.target_centre.copy(), pile_radius(
            self.n_particles, c.scene.particle_radius, c.lattice_spacing
        )

    def place_at_goal(self) -> None:
        self.set_particles(self.target)
        self.set_arm(self.goal_q)


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_BUILDER_ARGS = {"images", "scene"}
# GranularSceneConfig fields make_granular takes as keywords too
_SCENE_ARGS = ("n_particles", "particle_radius", "solver", "roll_damping", "timestep")


def granular_config(
    images: bool = True, image_size: int | tuple[int, int] = 64, **overrides
) -> GranularConfig:
    """The :class:`GranularConfig` with ``overrides`` (its fields, and the scene's
    ``n_particles``, ``particle_radius``, ``solver``, ``roll_damping``, ``timestep``).

    Raises:
        TypeError: for an unknown option, listing the known ones.
    """
    known = sorted({f.name for f in fields(GranularConfig)} - _BUILDER_ARGS) + list(_SCENE_ARGS)
    bad = sorted(set(overrides) - set(known))
    if bad:
        raise TypeError(f"unknown Granular option(s) {bad}; known: {sorted(known)}")
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    scene = GranularSceneConfig(camera=CameraConfig(**TOP_CAMERA, height=h, width=w))
    for name in _SCENE_ARGS:
        if name in overrides:
            setattr(scene, name, overrides.pop(name))
    cfg = GranularConfig(scene=scene, images=images)
    for name, value in overrides.items():
        setattr(cfg, name, value)
    return cfg


@ENVS.register("granular", description="Granular: a Panda pushes spheres into a target pile")
def make_granular(
    seed: int = 0,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    device: str | torch.device = "cpu",
    **overrides,
) -> GranularEnv:
    """Build a :class:`GranularEnv`; ``overrides`` set :class:`GranularConfig` fields (and
    the scene's ``n_particles``, ``particle_radius``, ``solver``, ``roll_damping``,
    ``timestep``).

    Raises:
        TypeError: for a keyword that is neither an argument nor a known field.
    """
    return GranularEnv(granular_config(images, image_size, **overrides), seed=seed,
                       device=device)  # fmt: skip


__all__ = [
    "PADDLE",
    "PARTICLE_PREFIX",
    "PUSHER",
    "GranularConfig",
    "GranularEnv",
    "GranularIndex",
    "GranularSceneConfig",
    "granular_config",
    "hex_lattice",
    "make_granular",
    "pile_radius",
    "tool_length",
]
