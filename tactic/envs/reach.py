"""Tabletop Reach: a Panda on a table carries a cube past blocks to a target.

The paper's Reach task (Sec. "Simulation task suite"; the hybrid world-model experiment B1):
"a Franka arm reaches across a table to move a cube to a target while avoiding obstacles".

Scene (attached to the arm's scene, :mod:`tactic.envs.scene`):

- robosuite's Panda (``load_robot("panda")``, no gripper) mounted on a table whose top is
  the base plane z = 0 (the scene's floor plane, recoloured and sized as the table top, with
  a visual slab under it);
- a cube of side ``2 cube_half`` held rigidly on the hand: a geom of the ``right_hand`` body
  (the flange), its centre ``cube_offset`` past the flange along the hand's z axis. It is
  part of the arm (segmented as ``keys.ROBOT``, no pad senses it: its contacts count as
  unsensed force) and collides with the table and the obstacles;
- up to ``n_boxes`` boxes and ``n_cylinders`` cylinders on mocap bodies, rigid, touching
  the arm (and the cube) but not each other or the table: the obstacles, segmented as
  ``keys.OBJECT``. A layout sets their size (``model.geom_size``; the model is compiled
  with the largest sizes, so the collision bounds stay conservative), pose and colour, and
  parks the unused ones out of reach;
- a target marker (a translucent cube, site group 4: hidden from the observation camera).

Layout (:meth:`ReachEnv.sample_layout`, parameters and reasons in docs/tasks.md): the cube's
start and target lie on opposite sides of the table (``y`` of opposite signs), both with the
hand pointing down and the hand's yaw turned by up to ``yaw_spread`` from facing the base;
start and goal configurations are IK solutions of those poses. One *blocker* stands on the
straight start-target line at a path fraction ``s ~ U(blocker_s)``, taller than the cube
flies there, so carrying the cube straight to the target runs into it; ``n_distractors``
more blocks stand around the start-target segment. Every block keeps ``clearance`` from the
arm and the cube at the start and the goal configurations.

Episode end: success when the cube's centre is within ``success_pos`` of the target (the
position only: a cube's yaw is irrelevant to "move a cube to a target"), or truncation after
``max_steps``. The goal entries are those of every arm task: the hand's (flange's) pose at
the goal configuration (``keys.GOAL_POS``, ``keys.GOAL_QUAT``) and that configuration
(``keys.GOAL_Q``); the cube's target is where the cube is when the hand is there.
``keys.GOAL_DIST`` is the cube's distance to its target.

The task is :class:`ReachEnv`, the hooks of :class:`~tactic.envs.arm.ArmEnv`; registered as
``"reach"``.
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
from tactic.envs.arm import ENVS, ArmConfig, ArmEnv
from tactic.envs.scene import ArmIndex, CameraConfig, SceneConfig
from tactic.geometry import mat_to_quat
from tactic.robots import Robot

_D = math.pi / 180
CUBE_GEOM = "cube"
TARGET_SITE = "cube_target"
OBSTACLE_PREFIX = "obstacle"
BOX, CYLINDER = "box", "cylinder"
_CUBE_RGBA = (0.0, 0.75, 0.75, 1.0)
_TABLE_RGBA = (0.62, 0.5, 0.36, 1.0)
_BOX_RGBA = (0.85, 0.3, 0.1, 1.0)
_CYLINDER_RGBA = (0.7, 0.2, 0.2, 1.0)
# the observation camera: across the table in front of the arm, aimed at the workspace
FRONT_CAMERA = dict(pos=(1.4, 0.0, 1.05), lookat=(0.4, 0.0, 0.15), fovy=45.0)
# the hand pointing down, its x axis along the base's +x: the orientation at zero yaw
_DOWN = np.diag([1.0, -1.0, -1.0])


@dataclass
class ReachSceneConfig(SceneConfig):
    """The arm's scene plus the table, the held cube and the obstacle slots."""

    # a front camera across the table, looking back at the workspace: from above the held
    # cube would hide under the hand
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(**FRONT_CAMERA))
    table_x: tuple[float, float] = (-0.3, 1.0)  # m, extent of the table top along x
    table_y: tuple[float, float] = (-0.75, 0.75)  # m, and along y
    cube_half: float = 0.025  # m, half the cube's side
    cube_offset: float = 0.03  # m, cube centre past the flange along the hand's z axis
    n_boxes: int = 4  # box slots
    n_cylinders: int = 3  # cylinder slots
    obstacle_friction: float = 0.5  # sliding friction with the arm


@dataclass
class ReachConfig(ArmConfig):
    """Everything that defines a Reach environment; the defaults are the benchmark task."""

    scene: ReachSceneConfig = field(default_factory=ReachSceneConfig)
    robot: str = "panda"
    skin_layout: str | None = "sim"  # the simulated skin over every link of the Panda
    max_steps: int = 1200  # 30 s episodes
    checkpoints: str | None = "reach"  # subfolder of the models trained on this task
    success_pos: float = 0.03  # m, cube centre to target
    reach_x: tuple[float, float] = (0.35, 0.6)  # m, x of the cube's start and target
    reach_y: tuple[float, float] = (0.15, 0.35)  # m, |y| of both, on opposite sides
    cube_z: tuple[float, float] = (0.05, 0.12)  # m, height of the cube's centre
    yaw_spread: float = 30 * _D  # rad, hand yaw about the vertical, around facing the base
    ik_pos_tol: float = 1e-3  # m, an IK solution must reach its pose this well
    ik_rot_tol: float = 0.01  # rad
    n_blockers: int = 1  # blocks on the straight start-target line
    blocker_s: tuple[float, float] = (0.35, 0.65)  # path fraction where a blocker stands
    n_distractors: tuple[int, int] = (1, 3)  # more blocks around the path (inclusive range)
    distractor_margin: float = 0.12  # m, the box around the start-target segment they fill
    p_box: float = 0.6  # probability that a block is a box (else a cylinder)
    box_half: tuple[float, float] = (0.03, 0.08)  # m, half side of a box, per axis
    cylinder_radius: tuple[float, float] = (0.03, 0.07)  # m
    height: tuple[float, float] = (0.15, 0.32)  # m, block height (both shapes)
    clearance: float = 0.02  # m, blocks keep this far from the arm and cube at start and goal
    min_base_dist: float = 0.25  # m, blocks stand at least this far from the base axis
    max_layout_tries: int = 100  # draws of start/target before giving up


def add_table(spec: mujoco.MjSpec, cfg: ReachSceneConfig) -> None:
    """The table top: the scene's floor plane sized to the table, and a slab under it."""
    (x0, x1), (y0, y1) = cfg.table_x, cfg.table_y
    centre, half = [(x0 + x1) / 2, (y0 + y1) / 2], [(x1 - x0) / 2, (y1 - y0) / 2]
    floor = spec.geom("floor")
    floor.pos = [*centre, 0.0]
    floor.size = [*half, 0.1]
    floor.rgba = list(_TABLE_RGBA)
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[*half, 0.025],
        pos=[*centre, -0.0255],
        rgba=[0.45, 0.35, 0.25, 1.0],
        contype=0,
        conaffinity=0,
    )


def add_cube(spec: mujoco.MjSpec, robot: Robot, cfg: ReachSceneConfig) -> None:
    """The held cube: a box geom on the robot's end-effector body (the flange)."""
    h = cfg.cube_half
    spec.body(robot.ee_link).add_geom(
        name=CUBE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[h, h, h],
        pos=[0.0, 0.0, cfg.cube_offset],
        rgba=list(_CUBE_RGBA),
        contype=1,  # like the arm's geoms: touches the table and the obstacles
        conaffinity=0,
        friction=[cfg.obstacle_friction, 0.005, 0.0001],
    )


def obstacle_slots(cfg: ReachSceneConfig) -> list[str]:
    """The shape of each obstacle slot, boxes first."""
    return [BOX] * cfg.n_boxes + [CYLINDER] * cfg.n_cylinders


def add_obstacles(spec: mujoco.MjSpec, cfg: ReachSceneConfig, largest: np.ndarray) -> None:
    """The obstacle slots on mocap bodies, compiled at their ``largest`` (3,) sizes."""
    for i, shape in enumerate(obstacle_slots(cfg)):
        body = spec.worldbody.add_body(
            name=f"{OBSTACLE_PREFIX}{i}", mocap=True, pos=list(_parking(i))
        )
        box = shape == BOX
        body.add_geom(
            name=f"{OBSTACLE_PREFIX}{i}_geom",
            type=mujoco.mjtGeom.mjGEOM_BOX if box else mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=list(largest) if box else [largest[0], largest[2], 0.0],
            rgba=list(_BOX_RGBA if box else _CYLINDER_RGBA),
            contype=2,
            conaffinity=1,
            friction=[cfg.obstacle_friction, 0.005, 0.0001],
        )


def _parking(i: int) -> np.ndarray:
    """An out-of-reach position (3,) for obstacle slot ``i``."""
    return np.array([-2.0 - 0.4 * i, 2.0, 0.5])


@dataclass
class _Blocks:
    """The blocks of a layout being drawn: per slot centre, half extents and yaw."""

    pos: np.ndarray  # (n_slots, 3) m
    size: np.ndarray  # (n_slots, 3) m: half x, half y, half height (a cylinder: r, r, h/2)
    yaw: np.ndarray  # (n_slots,) rad
    free: dict[str, list[int]]  # shape -> slots not placed yet
    placed: list[int]

    @classmethod
    def empty(cls, shapes: list[str]) -> _Blocks:
        n = len(shapes)
        free = {s: [i for i, x in enumerate(shapes) if x == s] for s in (BOX, CYLINDER)}
        pos = np.stack([_parking(i) for i in range(n)]).reshape(n, 3)
        return cls(pos, np.full((n, 3), 0.01), np.zeros(n), free, [])

    @staticmethod
    def radius(shape: str, half: np.ndarray) -> float:
        """The radius of a block's footprint (its bounding circle), m."""
        return float(np.hypot(half[0], half[1])) if shape == BOX else float(half[0])


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def solve_ik(
    robot: Robot,
    q_seed: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    iters: int = 100,
    damping: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped least-squares IK of the end-effector pose from seeds, batched over the seeds.

    Args:
        robot: the arm's kinematics (float64).
        q_seed: (M, n) seed configurations, rad.
        pos: (3,) target end-effector position, m; rot: (3, 3) target rotation.

    Returns:
        ``q`` (M, n) rad within the joint limits, and the remaining position error (M,) m
        and rotation error (M,) rad (geodesic angle) of each.
    """
    dt = robot.q_min.dtype
    q = torch.as_tensor(np.asarray(q_seed), dtype=dt).clone()
    p_g, R_g = torch.as_tensor(pos, dtype=dt), torch.as_tensor(rot, dtype=dt)
    eye = torch.eye(6, dtype=dt)
    for _ in range(iters):
        p, R = robot.ee_pose(q)
        # world-frame rotation error: 0.5 sum_i r_i x g_i over the columns (sin of the angle)
        e_rot = 0.5 * torch.linalg.cross(R, R_g.expand_as(R), dim=-2).sum(-1)
        e = torch.cat([p_g - p, e_rot], -1)  # (M, 6)
        J = robot.ee_jacobian(q)  # (M, 6, n)
        A = J @ J.transpose(-1, -2) + damping**2 * eye
        q = q + (J.transpose(-1, -2) @ torch.linalg.solve(A, e[..., None]))[..., 0]
        q = torch.maximum(torch.minimum(q, robot.q_max), robot.q_min)
    p, R = robot.ee_pose(q)
    dp = (p - p_g).norm(dim=-1)
    cos = ((R * R_g).sum((-2, -1)) - 1) / 2
    dr = torch.arccos(cos.clamp(-1.0, 1.0))
    return q.numpy(), dp.numpy(), dr.numpy()


@dataclass
class ReachIndex(ArmIndex):
    """The arm's ids plus the cube's, the obstacles' and the target marker's."""

    cube_geom: int
    obstacle_mocap: np.ndarray  # (n_slots,) mocap ids of the obstacle bodies
    obstacle_geoms: np.ndarray  # (n_slots,) geom ids of the obstacles
    target_site: int


class ReachEnv(ArmEnv):
    """Tabletop Reach as a torchrl environment producing the keys of :mod:`tactic.keys`.

    Args:
        cfg: task configuration.
        seed: seed of the layout/start/goal stream (``set_seed`` re-seeds it).
        robot: a loaded robot (``load_robot(cfg.robot, skin=cfg.skin_layout)`` when None).
        device: torch device of the produced tensors.

    Attributes (besides :class:`~tactic.envs.arm.ArmEnv`'s): ``goal_q`` (n,), ``goal_pos``
    (3,) and ``goal_rot`` (3, 3) of the hand at the goal, ``cube_target`` (3,) m, and the
    layout's obstacles ``obstacle_pos`` (n_slots, 3), ``obstacle_size`` (n_slots, 3) and
    ``obstacle_used`` (n_slots,).

    Examples:
        >>> from tactic.envs import make
        >>> env = make("reach", seed=0, images=False)
        >>> td = env.rollout(3)
        >>> td["next", "observation", "tactile"].shape[-1] == env.robot.n_taxels
        True
        >>> env.task.robot, env.task.n_dof, env.task.max_steps
        ('panda', 7, 1200)
    """

    cfg: ReachConfig
    ix: ReachIndex
    task_name = "reach"
    # pictures: from the front-left of the table, low enough to see the cube under the hand
    view_camera: ClassVar[dict[str, Any]] = dict(
        lookat=(0.45, 0.0, 0.15), distance=1.15, azimuth=155.0, elevation=-30.0
    )

    def __init__(
        self,
        cfg: ReachConfig | None = None,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(cfg or ReachConfig(), seed=seed, robot=robot, device=device)
        n, slots = self.robot.n_dof, len(self.shapes)
        self.goal_q = np.zeros(n)
        self.goal_pos = np.zeros(3)
        self.goal_rot = np.eye(3)
        self.cube_target = np.zeros(3)
        self.obstacle_pos = np.stack([_parking(i) for i in range(slots)]).reshape(slots, 3)
        self.obstacle_size = np.zeros((slots, 3))
        self.obstacle_used = np.zeros(slots, dtype=bool)

    @property
    def shapes(self) -> list[str]:
        """The shape of each obstacle slot."""
        return obstacle_slots(self.cfg.scene)

    # ------------------------------------------------------------------ scene hooks
    def _largest(self) -> np.ndarray:
        """The largest (half x, half y, half height) any block can have, m."""
        c = self.cfg
        r = max(c.box_half[1], c.cylinder_radius[1])
        return np.array([r, r, c.height[1] / 2])

    def add_props(self, spec: mujoco.MjSpec) -> None:
        spec.modelname = "tactic_reach"
        sc = self.cfg.scene
        add_table(spec, sc)
        add_cube(spec, self.robot, sc)
        add_obstacles(spec, sc, self._largest())
        h = sc.cube_half
        spec.worldbody.add_site(
            name=TARGET_SITE,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[h, h, h],
            rgba=[0.1, 0.9, 0.2, 0.4],
            group=4,
        )

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        names = [f"{OBSTACLE_PREFIX}{i}_geom" for i in range(len(self.shapes))]
        return np.array([model.geom(name).id for name in names])

    def index_scene(self, model: mujoco.MjModel) -> ReachIndex:
        arm = super().index_scene(model)
        slots = range(len(self.shapes))
        bodies = np.array([model.body(f"{OBSTACLE_PREFIX}{i}").id for i in slots], dtype=int)
        return ReachIndex(
            **vars(arm),
            cube_geom=model.geom(CUBE_GEOM).id,
            obstacle_mocap=model.body_mocapid[bodies].copy(),
            obstacle_geoms=self.object_geoms(model),
            target_site=model.site(TARGET_SITE).id,
        )

    # ------------------------------------------------------------------ obstacles
    def place_obstacles(self, pos: np.ndarray, size: np.ndarray, yaw: np.ndarray) -> None:
        """Pose and size every slot: centres ``pos`` (n_slots, 3) m, ``size`` (n_slots, 3)
        half extents (x, y, height/2; a cylinder's radius in x) m, ``yaw`` (n_slots,) rad."""
        m, d, ix = self.model, self.data, self.ix
        for i, shape in enumerate(self.shapes):
            g = ix.obstacle_geoms[i]
            hx, hy, hz = size[i]
            m.geom_size[g] = [hx, hy, hz] if shape == BOX else [hx, hz, 0.0]
            d.mocap_pos[ix.obstacle_mocap[i]] = pos[i]
            d.mocap_quat[ix.obstacle_mocap[i]] = mat_to_quat(_rz(float(yaw[i])))

    def robot_obstacle_contacts(self, margin: float = 0.0) -> list[tuple[int, float]]:
        """(slot, penetration m) per contact of the arm or the cube with an obstacle at the
        current state, counting gaps below ``margin`` m as contacts (penetration -gap).

        Runs MuJoCo's collision detection on the current kinematics (``set_arm`` first);
        the obstacles' margins are restored afterwards.
        """
        m, d, ix = self.model, self.data, self.ix
        geoms = ix.obstacle_geoms
        saved = m.geom_margin[geoms].copy()
        m.geom_margin[geoms] = margin
        try:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
        finally:
            m.geom_margin[geoms] = saved
        slot = {int(g): i for i, g in enumerate(geoms)}
        robot = self.skin.is_robot
        out = []
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            for a, b in ((g1, g2), (g2, g1)):
                if a in slot and robot[m.geom_bodyid[b]]:
                    out.append((slot[a], -float(c.dist)))
        return out

    def _clear_of(self, q: np.ndarray, margin: float) -> bool:
        """Whether the arm and cube at ``q`` keep ``margin`` m from every placed obstacle."""
        self.set_arm(q)
        return not self.robot_obstacle_contacts(margin)

    # ------------------------------------------------------------------ layout
    def cube_pose_ik(
        self, cube: np.ndarray, yaw: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """A configuration (n,) holding the cube's centre at ``cube`` (3,) m with the hand
        pointing down at ``yaw`` rad, with the hand's pose ``(p (3,), R (3, 3))``; None when
        IK finds none within the tolerances."""
        c, robot = self.cfg, self.robot
        R = _rz(yaw) @ _DOWN
        p = cube - R[:, 2] * c.scene.cube_offset
        home = np.asarray(robot.q_home, dtype=np.float64)
        seeds = np.tile(home, (3, 1))
        seeds[:, 0] = math.atan2(cube[1], cube[0])  # face the target with the base joint
        seeds[1, 6] += yaw - seeds[1, 0]
        seeds[2, 6] -= yaw - seeds[2, 0]
        q, dp, dr = solve_ik(robot, seeds, p, R)
        ok = (dp <= c.ik_pos_tol) & (dr <= c.ik_rot_tol)
        if not ok.any():
            return None
        best = int(np.argmin(np.where(ok, np.abs(q - home).sum(1), np.inf)))
        return q[best], p, R

    def _draw_block(self, rng: np.random.Generator) -> tuple[str, np.ndarray, float]:
        """A block's shape, half extents (3,) m and yaw rad."""
        c = self.cfg
        h = rng.uniform(*c.height) / 2
        if rng.uniform() < c.p_box:
            return BOX, np.array([*rng.uniform(*c.box_half, 2), h]), float(rng.uniform(0, math.pi))
        r = rng.uniform(*c.cylinder_radius)
        return CYLINDER, np.array([r, r, h]), 0.0

    def sample_layout(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Draw the cube's start and target, the configurations and the blocks.

        1. Start and target: ``x ~ U(reach_x)``, ``|y| ~ U(reach_y)`` on opposite sides
           (the side drawn), ``z ~ U(cube_z)``; the hand points down, its yaw is the
           bearing of the cube from the base plus ``U(-yaw_spread, yaw_spread)``. Both
           must have an IK solution (else redraw).
        2. ``n_blockers`` blocks on the straight start-target line at ``s ~ U(blocker_s)``,
           each keeping ``clearance`` from the arm and cube at both configurations (else
           redraw the block; a start/target with no blocker after 40 draws is redrawn).
        3. ``U{n_distractors}`` blocks uniform in the box around the start-target segment
           widened by ``distractor_margin``, with the same clearance, apart from the other
           blocks (footprints 1 cm apart) and ``min_base_dist`` from the base axis.

        Shapes: a box with probability ``p_box`` (half sides ``U(box_half)`` each, yaw
        ``U(0, pi)``), else a cylinder (radius ``U(cylinder_radius)``); heights ``U(height)``.
        A shape whose slots are all taken is replaced by the other one.
        """
        c = self.cfg
        for _ in range(c.max_layout_tries):
            side = rng.choice([-1.0, 1.0])
            ends = []
            for sign in (side, -side):
                x, y, z = rng.uniform(*c.reach_x), rng.uniform(*c.reach_y), rng.uniform(*c.cube_z)
                cube = np.array([x, sign * y, z])
                yaw = math.atan2(cube[1], cube[0]) + rng.uniform(-c.yaw_spread, c.yaw_spread)
                ends.append((cube, self.cube_pose_ik(cube, yaw)))
            if any(sol is None for _, sol in ends):
                continue
            (start, (q_start, _, _)), (target, (q_goal, _, _)) = ends
            blocks = _Blocks.empty(self.shapes)
            blockers = []
            for _ in range(40 * max(c.n_blockers, 1)):
                if len(blockers) >= c.n_blockers:
                    break
                s = rng.uniform(*c.blocker_s)
                xy = start[:2] + s * (target[:2] - start[:2])
                i = self._try_block(blocks, xy, (q_start, q_goal), rng)
                if i is not None:
                    blockers.append(i)
            if len(blockers) < c.n_blockers:
                continue
            lo = np.minimum(start[:2], target[:2]) - c.distractor_margin
            hi = np.maximum(start[:2], target[:2]) + c.distractor_margin
            n_extra = int(rng.integers(c.n_distractors[0], c.n_distractors[1] + 1))
            for _ in range(20 * n_extra):
                if len(blocks.placed) >= len(blockers) + n_extra:
                    break
                self._try_block(blocks, rng.uniform(lo, hi), (q_start, q_goal), rng)
            used = np.zeros(len(self.shapes), dtype=bool)
            used[blocks.placed] = True
            return dict(q_start=q_start, q_goal=q_goal, cube_start=start, cube_target=target,
                        obstacle_pos=blocks.pos, obstacle_size=blocks.size,
                        obstacle_yaw=blocks.yaw, obstacle_used=used,
                        blockers=np.array(blockers, dtype=int))  # fmt: skip
        raise RuntimeError(f"no Reach layout in {c.max_layout_tries} draws; check ReachConfig")

    def _try_block(
        self, blocks: _Blocks, xy: np.ndarray, qs: tuple[np.ndarray, ...], rng: np.random.Generator
    ) -> int | None:
        """Draw a block at ``xy`` (2,) m into a free slot of ``blocks``; its slot if it keeps
        its distances (base, other blocks, ``clearance`` from the arm at every ``q`` of
        ``qs``), else None (``blocks`` unchanged)."""
        c, shapes = self.cfg, self.shapes
        shape, half, yaw = self._draw_block(rng)
        if not blocks.free[shape]:
            shape = CYLINDER if shape == BOX else BOX
            if not blocks.free[shape]:
                return None
            if shape == CYLINDER:
                half, yaw = np.array([half[0], half[0], half[2]]), 0.0
        i = blocks.free[shape][0]
        r = blocks.radius(shape, half)
        if np.hypot(*xy) - r < c.min_base_dist:
            return None
        for j in blocks.placed:
            r_j = blocks.radius(shapes[j], blocks.size[j])
            if np.hypot(*(xy - blocks.pos[j, :2])) < r + r_j + 0.01:
                return None
        pos, size, yaws = blocks.pos.copy(), blocks.size.copy(), blocks.yaw.copy()
        pos[i], size[i], yaws[i] = [xy[0], xy[1], half[2]], half, yaw
        self.place_obstacles(pos, size, yaws)
        if not all(self._clear_of(q, c.clearance) for q in qs):
            return None
        blocks.pos, blocks.size, blocks.yaw = pos, size, yaws
        blocks.free[shape].pop(0)
        blocks.placed.append(i)
        return i

    # ------------------------------------------------------------------ episode hooks
    def sample_initial_state(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return self.sample_layout(rng)

    def apply_initial_state(self, state: dict[str, np.ndarray]) -> None:
        self.place_obstacles(state["obstacle_pos"], state["obstacle_size"], state["obstacle_yaw"])
        self.obstacle_pos = state["obstacle_pos"].copy()
        self.obstacle_size = state["obstacle_size"].copy()
        self.obstacle_used = state["obstacle_used"].copy()
        self.goal_q = np.asarray(state["q_goal"], dtype=np.float64)
        p, R = self.robot.ee_pose(torch.as_tensor(self.goal_q))
        self.goal_pos, self.goal_rot = p.numpy(), R.numpy()
        self.cube_target = self.goal_pos + self.goal_rot[:, 2] * self.cfg.scene.cube_offset
        self.model.site_pos[self.ix.target_site] = self.cube_target
        self.model.site_quat[self.ix.target_site] = mat_to_quat(self.goal_rot)

    # ------------------------------------------------------------------ goal hooks
    def goal_spec(self) -> dict:
        f32 = torch.float32
        return {
            keys.GOAL_POS: Unbounded(shape=(3,), dtype=f32),
            keys.GOAL_QUAT: Unbounded(shape=(4,), dtype=f32),
            keys.GOAL_Q: Unbounded(shape=(self.robot.n_dof,), dtype=f32),
        }

    def goal_entries(self) -> dict:
        return {
            keys.GOAL_POS: self.goal_pos,
            keys.GOAL_QUAT: mat_to_quat(self.goal_rot),
            keys.GOAL_Q: self.goal_q,
        }

    def cube_position(self) -> np.ndarray:
        """The cube's centre (3,) m in the simulator's current state."""
        return self.data.geom_xpos[self.ix.cube_geom].copy()

    def evaluate(self) -> tuple[bool, float]:
        dist = float(np.linalg.norm(self.cube_position() - self.cube_target))
        return dist <= self.cfg.success_pos, dist

    def goal_marker(self) -> tuple[np.ndarray, float]:
        return self.cube_target.copy(), self.cfg.success_pos

    def place_at_goal(self) -> None:
        self.set_arm(self.goal_q)

    # ------------------------------------------------------------------ diagnostics
    def straight_line_collides(self, mode: str = "joint", n_points: int = 60) -> bool:
        """Whether the straight way from the start to the goal hits an obstacle.

        ``mode="joint"``: joint-space interpolation from ``q_start`` to ``q_goal``;
        ``mode="ee"``: the cube carried on the straight line from its start to its target,
        the hand's rotation interpolated (slerp), each point solved by IK from the previous
        one. A contact of the arm or the cube with a block counts (penetration > 0). The
        simulator state is restored afterwards.
        """
        if mode not in ("joint", "ee"):
            raise ValueError(f"unknown mode {mode!r}; known: 'joint', 'ee'")
        saved = (self.data.qpos.copy(), self.data.qvel.copy())
        q_s, q_g = self.layout["q_start"], self.goal_q
        hit = False
        q_prev = q_s[None]
        if mode == "ee":
            from scipy.spatial.transform import Rotation, Slerp

            p0, R0 = self.robot.ee_pose(torch.as_tensor(q_s))
            p0, R0 = p0.numpy(), R0.numpy()
            slerp = Slerp([0, 1], Rotation.from_matrix(np.stack([R0, self.goal_rot])))
        for s in np.linspace(0, 1, n_points):
            if mode == "joint":
                q = (1 - s) * q_s + s * q_g
            else:
                R = slerp(s).as_matrix()
                p = (1 - s) * p0 + s * self.goal_pos
                q_prev = solve_ik(self.robot, q_prev, p, R, iters=20)[0]
                q = q_prev[0]
            self.set_arm(q)
            if any(pen > 0 for _, pen in self.robot_obstacle_contacts()):
                hit = True
                break
        self.data.qpos[:], self.data.qvel[:] = saved
        mujoco.mj_forward(self.model, self.data)
        return hit


_BUILDER_ARGS = {"images", "scene"}  # set by make_reach's own arguments


def reach_config(
    images: bool = True, image_size: int | tuple[int, int] = 64, **overrides
) -> ReachConfig:
    """The :class:`ReachConfig` with ``overrides`` (field names).

    Raises:
        TypeError: for an unknown option.
    """
    known = sorted({f.name for f in fields(ReachConfig)} - _BUILDER_ARGS)
    bad = sorted(set(overrides) - set(known))
    if bad:
        raise TypeError(f"unknown Reach option(s) {bad}; ReachConfig fields: {known}")
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    scene = ReachSceneConfig(camera=CameraConfig(**FRONT_CAMERA, height=h, width=w))
    cfg = ReachConfig(scene=scene, images=images)
    for name, value in overrides.items():
        setattr(cfg, name, value)
    return cfg


@ENVS.register("reach", description="Tabletop Reach: a Panda carries a cube past blocks")
def make_reach(
    seed: int = 0,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    device: str | torch.device = "cpu",
    **overrides,
) -> ReachEnv:
    """Build a :class:`ReachEnv`; ``overrides`` set :class:`ReachConfig` fields.

    Raises:
        TypeError: for a keyword that is neither an argument nor a ``ReachConfig`` field.
    """
    return ReachEnv(reach_config(images, image_size, **overrides), seed=seed, device=device)


__all__ = [
    "CUBE_GEOM",
    "OBSTACLE_PREFIX",
    "TARGET_SITE",
    "ReachConfig",
    "ReachEnv",
    "ReachIndex",
    "ReachSceneConfig",
    "make_reach",
    "reach_config",
    "solve_ik",
]
