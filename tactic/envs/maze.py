"""The 3D Maze: reach a target end-effector pose through a field of vertical poles.

Two layout generators (``MazeConfig.layout``; parameters and reasons in docs/tasks.md):

- ``"v1"``, the task ``maze`` (default): the goal's base joint is turned 25-45 degrees to a
  random side, so the straight joint-space path sweeps the forearm and wrists across the
  pole rows; one *blocker* is placed where a distal link passes on that path (rigid with
  probability 0.7, else stiff); the v0 grid fills the rest (no drops), each grid pole stiff
  with probability 0.2, else compliant. Poles of three stiffnesses (5000 / 400 / 40 N m/rad)
  and colours (near black to red). 14 poles, 60 s episodes, the 168-pad simulated skin.
  Dynamic variant: the blocker and the three poles nearest to it move along y, 5 cm at
  2 cm/s.
- ``"v0"``, the task ``maze-v0`` (the original, unchanged): a 3 x 4 grid, rows at x = 0.30,
  0.40, 0.50 and columns at y = -0.18, -0.06, 0.06, 0.18, each pole jittered by +-``jitter``
  and dropped with probability ``p_drop``; one stiffness (60 N m/rad); 30 s episodes; the
  22-pad hardware skin. Dynamic variant: the four poles nearest the field centre move along
  y, 3 cm at 1 cm/s (the paper's real maze).

In both, the goal is a configuration ``q_goal = q_goal_nominal + U(-goal_spread,
goal_spread)`` per joint whose forward kinematics is the target pose (so it is reachable and
an IK solution is known); poles that would cut into the arm at ``q_goal`` by more than
``goal_clearance`` are pushed sideways (never a blocker), and poles touching the arm at
``q_start = q_start_nominal + U(-start_spread, start_spread)`` until it starts free of
contact.

Episode end: success when the end-effector is within ``success_pos`` metres and
``success_rot`` radians (geodesic angle) of the target, or truncation after
``max_steps``. ``force_violation`` flags steps where any taxel reads more than ``f_safe``.

Scene props (attached to the arm's scene, :mod:`tactic.envs.scene`): ``n_poles`` vertical
cylinders, each on a mocap base with two spring-loaded hinges (x and y) at the floor, so
pushing a pole tilts it against a torsional spring (bounded, physically sensible contact
forces instead of an immovable wall); poles touch the arm but neither each other nor the
floor (their bases are anchored), which keeps the contact list short; a new layout only
moves the mocap bases. A goal marker site (group 4: hidden from the observation camera).

The task is :class:`MazeEnv`, the hooks of :class:`~tactic.envs.arm.ArmEnv`; the arm, skin,
camera, mask, specs and stepping are the base's. Registered as ``"maze"`` and
``"maze-dynamic"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import mujoco
import numpy as np
import torch

from tactic.envs.arm import ENVS, ArmConfig, ArmEnv, PlanningScene, PoseGoalMixin
from tactic.envs.scene import ArmIndex, CameraConfig, SceneConfig
from tactic.geometry import rotation_angle
from tactic.robots import Robot

_D = math.pi / 180
_SOFT_RGBA = (0.85, 0.2, 0.2, 1.0)  # compliant poles: red (every v0 pole)
_RIGID_RGBA = (0.15, 0.15, 0.18, 1.0)  # rigid poles: near black; stiff ones in between
POLE_PREFIX = "pole"
GOAL_SITE = "goal_marker"


@dataclass
class MazeSceneConfig(SceneConfig):
    """The arm's scene plus the physical constants of the poles (layout: ``MazeConfig``)."""

    n_poles: int = 14  # poles in the scene (a layout may park unused ones out of reach)
    pole_radius: float = 0.02  # m
    pole_height: float = 0.75  # m, taller than the arm can pass over toward the goal
    pole_stiffness: float = 60.0  # N m / rad, per base hinge
    pole_damping: float = 1.5  # N m s / rad
    pole_mass: float = 0.3  # kg
    pole_friction: float = 0.3  # sliding friction with the arm


@dataclass
class MazeConfig(ArmConfig):
    """Everything that defines a Maze environment; the defaults are the benchmark task."""

    scene: MazeSceneConfig = field(default_factory=MazeSceneConfig)
    skin_layout: str | None = "sim"  # the simulated skin over every link (docs/tasks.md)
    max_steps: int = 2400  # 60 s episodes
    # subfolder of a checkpoint directory holding the models trained on this Maze (None: the
    # top level, where the models of the original Maze live)
    checkpoints: str | None = "maze"
    dynamic: bool = False  # move the four central poles
    # the planner settings frozen for this task (TaskSpec.planner): HybridConfig's defaults.
    # The offline weight sweep on seeds 100-104 chose c_goal x32 and the value x1000, which
    # failed in closed loop where the defaults succeeded (docs/world_model.md, "Tuning the
    # learned terms' weights"), so it was not adopted
    planner: tuple = ()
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
    dyn_amplitude: float = 0.05  # m, triangle-wave amplitude of the moving poles
    dyn_speed: float = 0.02  # m/s
    # ---- the layout generator; "v0" is the original grid (kept as the task "maze-v0"),
    # "v1" adds blockers on the start-goal path and poles of three stiffnesses (docs/tasks.md)
    layout: str = "v1"
    n_blockers: int = 1  # v1: poles placed on the straight joint-space start-goal path
    blocker_s: tuple[float, float] = (0.3, 0.8)  # v1: path fraction where blockers sit
    p_rigid: float = 0.7  # v1: probability that a blocker is rigid (else stiff)
    p_stiff: float = 0.2  # v1: probability that a grid pole is stiff (else compliant)
    k_rigid: float = 5000.0  # N m / rad, v1: a rigid pole tilts 1.2 mrad under 15 N at 0.4 m
    k_stiff: float = 400.0  # N m / rad, v1: 15 N at 0.4 m tilts it 6 mm
    k_soft: float = 40.0  # N m / rad, v1: 15 N at 0.4 m tilts it 6 cm
    goal_yaw: tuple[float, float] = (25 * _D, 45 * _D)  # rad, v1: |q_goal[0]|, random sign


def add_poles(spec: mujoco.MjSpec, cfg: MazeSceneConfig) -> None:
    """The ``n_poles`` spring-hinged poles on mocap bases (parked until a layout places them)."""
    world = spec.worldbody
    for i in range(cfg.n_poles):
        base = world.add_body(name=f"{POLE_PREFIX}{i}_base", mocap=True, pos=[2.0 + i, 2.0, 0])
        pole = base.add_body(name=f"{POLE_PREFIX}{i}")
        for axis, tag in (([1, 0, 0], "x"), ([0, 1, 0], "y")):
            pole.add_joint(
                name=f"{POLE_PREFIX}{i}_hinge_{tag}",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=axis,
                stiffness=cfg.pole_stiffness,
                damping=cfg.pole_damping,
                range=[-0.5, 0.5],
                limited=True,
            )
        pole.add_geom(
            name=f"{POLE_PREFIX}{i}_geom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[cfg.pole_radius, cfg.pole_height / 2, 0],
            pos=[0, 0, cfg.pole_height / 2],
            mass=cfg.pole_mass,
            rgba=list(_SOFT_RGBA),
            contype=2,
            conaffinity=1,
            friction=[cfg.pole_friction, 0.005, 0.0001],
        )


@dataclass
class MazeIndex(ArmIndex):
    """The arm's ids plus the poles' and the goal marker's."""

    pole_mocap: np.ndarray  # (n_poles,) mocap ids of the pole bases
    pole_dof: np.ndarray  # (n_poles, 2) dof addresses of the pole hinges
    pole_qpos: np.ndarray  # (n_poles, 2) qpos addresses of the pole hinges
    pole_geoms: np.ndarray  # (n_poles,) geom ids of the poles
    pole_joints: np.ndarray  # (n_poles, 2) joint ids of the pole hinges
    goal_site: int


def pole_geoms(model: mujoco.MjModel, n_poles: int) -> np.ndarray:
    """Geom ids (n_poles,) of the poles."""
    return np.array([model.geom(f"{POLE_PREFIX}{i}_geom").id for i in range(n_poles)])


class MazeEnv(PoseGoalMixin, ArmEnv):
    """3D Maze as a torchrl environment producing the keys of :mod:`tactic.keys`.

    Args:
        cfg: task configuration.
        seed: seed of the layout/start/goal stream (``set_seed`` re-seeds it).
        robot: a loaded robot (``load_robot(cfg.robot)`` when None).
        device: torch device of the produced tensors.

    Attributes (besides :class:`~tactic.envs.arm.ArmEnv`'s): ``goal_q`` (n,), ``goal_pos``
    (3,) and ``goal_rot`` (3, 3) of the target; ``pole_home`` (n_poles, 3) the layout's pole
    bases; ``dynamic_poles`` indices of the moving poles.

    Examples:
        >>> from tactic.envs import make
        >>> env = make("maze", seed=0, images=False)
        >>> td = env.rollout(3)
        >>> td["next", "observation", "tactile"].shape  # the simulated skin: 168 pads
        torch.Size([3, 168])
        >>> env.task.f_safe, env.task.n_dof, env.task.max_steps
        (15.0, 7, 2400)
    """

    cfg: MazeConfig
    ix: MazeIndex

    def __init__(
        self,
        cfg: MazeConfig | None = None,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(cfg or MazeConfig(), seed=seed, robot=robot, device=device)
        n = self.robot.n_dof
        self.goal_q = np.zeros(n)
        self.goal_pos = np.zeros(3)
        self.goal_rot = np.eye(3)
        self.pole_home = np.zeros((self.cfg.scene.n_poles, 3))
        self.dynamic_poles = np.zeros((0,), dtype=int)
        # the four distal link frames (forearm to bracelet on the Gen3): v1 blockers sit at
        # the middles of the three segments between them, i.e. on the forearm and wrists
        self._skin_bodies = [self.model.body(b).id for b in self.robot.link_names[-4:]]
        self._dyn_phase = np.zeros(0)

    @property
    def task_name(self) -> str:
        base = "maze-v0" if self.cfg.layout == "v0" else "maze"
        return f"{base}-dynamic" if self.cfg.dynamic else base

    # ------------------------------------------------------------------ scene hooks
    def add_props(self, spec: mujoco.MjSpec) -> None:
        spec.modelname = "tactic_maze"
        add_poles(spec, self.cfg.scene)
        spec.worldbody.add_site(
            name=GOAL_SITE,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.02, 0, 0],
            rgba=[0.1, 0.9, 0.2, 0.6],
            group=4,
        )

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        return pole_geoms(model, self.cfg.scene.n_poles)

    def index_scene(self, model: mujoco.MjModel) -> MazeIndex:
        arm = super().index_scene(model)
        n = self.cfg.scene.n_poles
        hinges = [[model.joint(f"{POLE_PREFIX}{i}_hinge_{t}").id for t in "xy"] for i in range(n)]
        bases = [model.body(f"{POLE_PREFIX}{i}_base").id for i in range(n)]
        return MazeIndex(
            **vars(arm),
            pole_mocap=model.body_mocapid[np.array(bases, dtype=int)].copy(),
            pole_dof=model.jnt_dofadr[np.array(hinges)].copy(),
            pole_qpos=model.jnt_qposadr[np.array(hinges)].copy(),
            pole_geoms=pole_geoms(model, n),
            pole_joints=np.array(hinges, dtype=int),
            goal_site=model.site(GOAL_SITE).id,
        )

    # ------------------------------------------------------------------ layout
    def robot_pole_penetrations(self) -> list[tuple[int, float, np.ndarray]]:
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

    def sample_layout(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Draw pole bases (n_poles, 3), their stiffness (n_poles,), ``q_start`` and ``q_goal``."""
        if self.cfg.layout == "v0":
            return self.sample_layout_v0(rng)
        if self.cfg.layout == "v1":
            return self.sample_layout_v1(rng)
        raise ValueError(f"unknown Maze layout {self.cfg.layout!r}; known: 'v0', 'v1'")

    def sample_layout_v0(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The original grid: jittered 3 x 4 poles of one stiffness, some dropped."""
        cfg, n_dof = self.cfg, self.robot.n_dof
        grid = np.array([(x, y) for x in cfg.pole_rows for y in cfg.pole_cols])
        n = cfg.scene.n_poles
        if len(grid) != n:
            raise ValueError(f"pole grid has {len(grid)} cells but the scene has {n} poles")
        xy = grid + rng.uniform(-cfg.jitter, cfg.jitter, grid.shape)
        dropped = rng.uniform(size=n) < cfg.p_drop
        q_start = np.asarray(cfg.q_start_nominal) + rng.uniform(-1, 1, n_dof) * cfg.start_spread
        q_goal = np.asarray(cfg.q_goal_nominal) + rng.uniform(-1, 1, n_dof) * cfg.goal_spread
        lo, hi = self.robot.q_min.numpy(), self.robot.q_max.numpy()
        q_start, q_goal = np.clip(q_start, lo, hi), np.clip(q_goal, lo, hi)
        bases = np.column_stack([xy, np.zeros(n)])
        bases[dropped] = self.parking(np.flatnonzero(dropped))
        # clear the start (fully) and the goal (up to goal_clearance) configurations: push
        # poles that cut into the arm sideways, alternating until both hold
        self._clear_start_and_goal(bases, q_start, q_goal, fixed=0)
        stiffness = np.full(n, cfg.scene.pole_stiffness)
        return dict(poles=bases, q_start=q_start, q_goal=q_goal, dropped=dropped,
                    stiffness=stiffness)  # fmt: skip

    def _clear_start_and_goal(
        self, bases: np.ndarray, q_start: np.ndarray, q_goal: np.ndarray, fixed: int
    ) -> None:
        """Push poles ``fixed:`` sideways (in place) until ``q_start`` is free of contact and
        ``q_goal`` penetrates no pole by more than ``goal_clearance``, alternating."""
        limits = ((q_start, 0.0), (q_goal, self.cfg.goal_clearance))
        for _ in range(30):
            moved = False
            for q, clearance in limits:
                self.place_poles(bases)
                self.set_arm(q)
                worst: dict[int, tuple[float, np.ndarray]] = {}
                for i, pen, normal in self.robot_pole_penetrations():
                    if i >= fixed and pen > clearance and pen > worst.get(i, (0.0, None))[0]:
                        worst[i] = (pen, normal)
                for i, (pen, normal) in worst.items():
                    d = normal[:2] / max(np.linalg.norm(normal[:2]), 1e-9)
                    bases[i, :2] += d * (pen - 0.5 * clearance + 0.002)
                    moved = True
            if not moved:
                break

    def _path_points(self, q: np.ndarray) -> np.ndarray:
        """Points (3, 3) on the distal links at ``q``: forearm, wrist 1 and wrist 2 middles."""
        self.set_arm(q)
        x = self.data.xpos
        a, b, c, d = (x[i] for i in self._skin_bodies)
        return np.stack([0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + d)])

    def sample_layout_v1(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Blockers on the straight start-goal path, then the jittered grid, three stiffnesses.

        1. ``q_start`` and ``q_goal`` as in v0, with the goal's base joint turned by
           ``U(goal_yaw)`` to a random side, so the straight joint-space path sweeps the
           forearm and wrists across the field.
        2. Up to ``n_blockers`` poles are placed where a link middle (forearm, wrist 1,
           wrist 2) passes at a random path fraction ``s ~ U(blocker_s)``, provided they
           touch neither the start nor the goal configuration; each is rigid with
           probability ``p_rigid``, else stiff. Pushing straight through them fails.
        3. The grid of v0 (jittered, no drops) fills the rest, except cells within 7 cm of a
           blocker; each grid pole is stiff with probability ``p_stiff``, else compliant.
           The start and goal are cleared as in v0 (blockers are never moved).
        """
        cfg, n_dof, n = self.cfg, self.robot.n_dof, self.cfg.scene.n_poles
        q_start = np.asarray(cfg.q_start_nominal) + rng.uniform(-1, 1, n_dof) * cfg.start_spread
        q_goal = np.asarray(cfg.q_goal_nominal) + rng.uniform(-1, 1, n_dof) * cfg.goal_spread
        q_goal[0] = rng.choice([-1.0, 1.0]) * rng.uniform(*cfg.goal_yaw)
        lo, hi = self.robot.q_min.numpy(), self.robot.q_max.numpy()
        q_start, q_goal = np.clip(q_start, lo, hi), np.clip(q_goal, lo, hi)
        bases = self.parking(np.arange(n))
        stiffness = np.full(n, cfg.k_soft)
        nb = 0
        for _ in range(40 * max(cfg.n_blockers, 1)):
            if nb >= cfg.n_blockers:
                break
            s = rng.uniform(*cfg.blocker_s)
            pts = self._path_points((1 - s) * q_start + s * q_goal)
            p = pts[rng.integers(len(pts))]
            kind = rng.uniform()
            if p[2] > cfg.scene.pole_height or np.hypot(p[0], p[1]) < 0.2:
                continue  # above the poles, or so close to the base it would hit the shoulder
            if nb and np.linalg.norm(bases[:nb, :2] - p[:2], axis=1).min() < 0.06:
                continue
            trial = bases.copy()
            trial[nb] = [p[0], p[1], 0.0]
            self.place_poles(trial)
            self.set_arm(q_start)
            if any(i == nb for i, _, _ in self.robot_pole_penetrations()):
                continue
            self.set_arm(q_goal)
            if any(i == nb for i, _, _ in self.robot_pole_penetrations()):
                continue
            bases = trial
            stiffness[nb] = cfg.k_rigid if kind < cfg.p_rigid else cfg.k_stiff
            nb += 1
        grid = np.array([(x, y) for x in cfg.pole_rows for y in cfg.pole_cols])
        xy = grid + rng.uniform(-cfg.jitter, cfg.jitter, grid.shape)
        kinds = rng.uniform(size=len(grid))
        j = nb
        for g, kind in zip(xy, kinds, strict=True):
            if j >= n:
                break
            if nb and np.linalg.norm(bases[:nb, :2] - g, axis=1).min() <= 0.07:
                continue
            bases[j] = [g[0], g[1], 0.0]
            stiffness[j] = cfg.k_stiff if kind < cfg.p_stiff else cfg.k_soft
            j += 1
        dropped = np.arange(n) >= j
        self._clear_start_and_goal(bases, q_start, q_goal, fixed=nb)
        return dict(poles=bases, q_start=q_start, q_goal=q_goal, dropped=dropped,
                    stiffness=stiffness, blockers=np.arange(nb))  # fmt: skip

    def parking(self, idx: np.ndarray) -> np.ndarray:
        """Out-of-reach bases (len(idx), 3) for the poles ``idx`` a layout does not use."""
        return np.column_stack([-1.5 - 0.1 * idx, 1.5 + 0 * idx, 0 * idx]).astype(float)

    def place_poles(self, bases: np.ndarray) -> None:
        """Move the pole bases to ``bases`` (n_poles, 3), poles upright and at rest."""
        self.data.mocap_pos[self.ix.pole_mocap] = bases
        self.data.qpos[self.ix.pole_qpos.reshape(-1)] = 0
        self.data.qvel[self.ix.pole_dof.reshape(-1)] = 0

    # ------------------------------------------------------------------ episode hooks
    def sample_initial_state(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return self.sample_layout(rng)

    def apply_initial_state(self, state: dict[str, np.ndarray]) -> None:
        self.place_poles(state["poles"])
        k = state["stiffness"]
        self.model.jnt_stiffness[self.ix.pole_joints.reshape(-1)] = np.repeat(k, 2)
        if self.cfg.layout != "v0":  # the camera sees the kind: darker is stiffer
            shade = np.clip(np.log10(k / self.cfg.k_soft) / 2.1, 0.0, 1.0)[:, None]
            rgba = (1 - shade) * np.array(_SOFT_RGBA) + shade * np.array(_RIGID_RGBA)
            self.model.geom_rgba[self.ix.pole_geoms] = rgba
        self.pole_home = state["poles"].copy()
        self.goal_q = state["q_goal"]
        p, R = self.robot.ee_pose(torch.as_tensor(self.goal_q))
        self.goal_pos, self.goal_rot = p.numpy(), R.numpy()
        self.data.site_xpos[self.ix.goal_site] = self.goal_pos
        self.model.site_pos[self.ix.goal_site] = self.goal_pos

    def start_episode(self, rng: np.random.Generator) -> None:
        if not self.cfg.dynamic:
            return
        live = np.flatnonzero(~self.layout["dropped"])
        blockers = self.layout.get("blockers", np.zeros(0, dtype=int))
        if len(blockers):  # v1: the blockers and the poles nearest the first one move
            centre = self.layout["poles"][blockers[0], :2]
        else:  # v0: the four poles nearest the field centre
            centre = np.array([np.mean(self.cfg.pole_rows), 0.0])
        dist = np.linalg.norm(self.layout["poles"][live, :2] - centre, axis=1)
        self.dynamic_poles = live[np.argsort(dist, kind="stable")[:4]]
        self._dyn_phase = rng.uniform(0, 1, len(self.dynamic_poles))
        self.update_props(self._time)
        mujoco.mj_forward(self.model, self.data)

    def update_props(self, t: float) -> None:
        """Dynamic variant: the moving poles follow a triangle wave in y of the time ``t`` s."""
        if not len(self.dynamic_poles):
            return
        A, v = self.cfg.dyn_amplitude, self.cfg.dyn_speed
        period = 4 * A / v
        s = (t / period + self._dyn_phase) % 1.0  # triangle wave in [-A, A]
        tri = A * (4 * np.abs(s - 0.5) - 1)
        pos = self.pole_home[self.dynamic_poles].copy()
        pos[:, 1] += tri
        self.data.mocap_pos[self.ix.pole_mocap[self.dynamic_poles]] = pos

    # ------------------------------------------------------------------ goal hooks
    def goal_error(self) -> tuple[float, float]:
        """(position error m, rotation error rad) of the end-effector to the target."""
        p, R = self.ee_pose()
        return float(np.linalg.norm(p - self.goal_pos)), rotation_angle(R, self.goal_rot)

    def evaluate(self) -> tuple[bool, float]:
        dp, dr = self.goal_error()
        return dp <= self.cfg.success_pos and dr <= self.cfg.success_rot, dp

    def place_at_goal(self) -> None:
        self.place_poles(self.pole_home)
        self.set_arm(self.goal_q)

    def planning_scene(self) -> PlanningScene:
        """The layout's poles upright at their bases (also in the dynamic variant), each a
        compliant prop with the scene's nominal hinge stiffness."""
        scene = super().planning_scene()
        scene.mocap_pos[self.ix.pole_mocap] = self.layout["poles"]
        scene.compliant_geoms = self.ix.pole_geoms.copy()
        scene.hinge_stiffness = float(self.cfg.scene.pole_stiffness)
        return scene

    # ------------------------------------------------------------------ diagnostics
    def straight_line_collides(self, n_points: int = 60) -> bool:
        """Whether joint-space interpolation from the start to ``q_goal`` hits a pole.

        A measurable proxy for "the maze needs whole-arm contact" (uses the current layout;
        restores the simulator state afterwards).
        """
        saved = (self.data.qpos.copy(), self.data.qvel.copy(), self.data.mocap_pos.copy())
        self.place_poles(self.pole_home)
        hit = False
        for s in np.linspace(0, 1, n_points):
            self.set_arm((1 - s) * self.layout["q_start"] + s * self.goal_q)
            if any(pen > 0 for _, pen, _ in self.robot_pole_penetrations()):
                hit = True
                break
        self.data.qpos[:], self.data.qvel[:], self.data.mocap_pos[:] = saved
        mujoco.mj_forward(self.model, self.data)
        return hit


_BUILDER_ARGS = {"dynamic", "images", "scene"}  # set by make_maze's own arguments

# the Maze versions as differences from MazeConfig's defaults (docs/tasks.md gives the why)
VERSIONS: dict[str, dict] = {
    "v1": {},
    # the original Maze: the 3 x 4 grid of one stiffness, the 22-pad hardware skin, 30 s
    # episodes (kept for comparison with earlier results and for the shipped checkpoints)
    "v0": {
        "layout": "v0",
        "n_poles": 12,
        "skin_layout": "kinova-22",
        "max_steps": 1200,
        "goal_yaw": (0.0, 0.0),
        "dyn_amplitude": 0.03,
        "dyn_speed": 0.01,
        "checkpoints": None,
    },
}


def maze_config(
    version: str = "v1",
    dynamic: bool = False,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    **overrides,
) -> MazeConfig:
    """The :class:`MazeConfig` of a Maze ``version`` with ``overrides`` (field names).

    Raises:
        KeyError: for an unknown version; TypeError: for an unknown option.
    """
    if version not in VERSIONS:
        raise KeyError(f"unknown Maze version {version!r}; known versions: {sorted(VERSIONS)}")
    known = sorted({f.name for f in fields(MazeConfig)} - _BUILDER_ARGS)
    bad = sorted(set(overrides) - set(known) - {"n_poles"})
    if bad:
        raise TypeError(f"unknown Maze option(s) {bad}; MazeConfig fields: {known}")
    values = {**VERSIONS[version], **overrides}
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    scene = MazeSceneConfig(camera=CameraConfig(height=h, width=w))
    if "n_poles" in values:
        scene.n_poles = values.pop("n_poles")
    cfg = MazeConfig(scene=scene, dynamic=dynamic, images=images)
    for name, value in values.items():
        setattr(cfg, name, value)
    return cfg


def make_maze(
    seed: int = 0,
    dynamic: bool = False,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    device: str | torch.device = "cpu",
    version: str = "v1",
    **overrides,
) -> MazeEnv:
    """Build a :class:`MazeEnv` of ``version``; ``overrides`` set :class:`MazeConfig` fields.

    Raises:
        TypeError: for a keyword that is neither an argument nor a ``MazeConfig`` field.
    """
    cfg = maze_config(version, dynamic, images, image_size, **overrides)
    return MazeEnv(cfg, seed=seed, device=device)


def _register(name: str, version: str, dynamic: bool, description: str) -> None:
    def build(
        seed: int = 0,
        images: bool = True,
        image_size: int | tuple[int, int] = 64,
        device: str | torch.device = "cpu",
        **overrides,
    ) -> MazeEnv:
        return make_maze(seed, dynamic, images, image_size, device, version, **overrides)

    build.__doc__ = f"{description} (:func:`make_maze` with version={version!r})."
    ENVS.register(name, build, description=description)


_register("maze", "v1", False, "3D Maze: a blocked straight path, poles of three stiffnesses")
_register("maze-dynamic", "v1", True, "3D Maze with four poles moving at 2 cm/s, 5 cm")
_register("maze-v0", "v0", False, "the original 3D Maze: one pole stiffness, 22-pad skin")
_register("maze-v0-dynamic", "v0", True, "the original 3D Maze, four poles moving at 1 cm/s")


__all__ = [
    "GOAL_SITE",
    "POLE_PREFIX",
    "MazeConfig",
    "MazeEnv",
    "MazeIndex",
    "MazeSceneConfig",
    "add_poles",
    "maze_config",
    "make_maze",
]
