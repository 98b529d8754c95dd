"""MuJoCo scene of the 3D Maze, built with ``MjSpec`` around robosuite's Kinova3 model.

The scene is compiled once per environment; a new maze layout only moves bodies (every pole
hangs from a mocap base), so resets never recompile the model or the renderer.

Scene contents, in the robot base frame (the world frame; x forward, z up):

- the Gen3 arm at the origin, its collision hulls as in robosuite, joint armature added
  (harmonic-drive reflected inertia) so the 1 kHz impedance law is well conditioned, and
  gravity compensated (``gravcomp``) as the real arm's firmware does;
- ``n_poles`` vertical cylinders ("poles"), each on a mocap base with two spring-loaded
  hinges (x and y) at the floor: pushing a pole tilts it against a torsional spring, which
  gives bounded, physically sensible contact forces instead of an immovable wall;
- a floor, one directional light without shadows, an overhead camera ``overhead``;
- collision filtering: the arm touches poles and floor; poles touch neither each other
  nor the floor (their bases are anchored), which keeps the contact list short;
- a goal marker site (group 4: hidden from the observation camera).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tactic.robots import Robot

CAMERA = "overhead"
POLE_PREFIX = "pole"
GOAL_SITE = "goal_marker"
TAXEL_PREFIX = "taxel"


@dataclass
class CameraConfig:
    """Overhead RGB-D camera.

    The camera looks straight down from ``pos``; its image "up" points along the base's
    +x axis, so the robot appears at the bottom of the frame and the maze above it.
    """

    pos: tuple[float, float, float] = (0.42, 0.0, 1.9)  # m, in the base frame
    fovy: float = 32.0  # deg, vertical field of view
    height: int = 64  # px
    width: int = 64  # px


@dataclass
class SceneConfig:
    """Physical constants of the maze scene (the layout distribution is in ``MazeConfig``)."""

    n_poles: int = 12  # poles in the scene (a layout may park unused ones out of reach)
    pole_radius: float = 0.02  # m
    pole_height: float = 0.75  # m, taller than the arm can pass over toward the goal
    pole_stiffness: float = 60.0  # N m / rad, per base hinge
    pole_damping: float = 1.5  # N m s / rad
    pole_mass: float = 0.3  # kg
    pole_friction: float = 0.3  # sliding friction with the arm
    timestep: float = 0.001  # s, physics step (the paper's 1 kHz low-level controller)
    armature: tuple[float, ...] = (0.15, 0.15, 0.15, 0.15, 0.08, 0.08, 0.08)  # kg m^2
    taxel_sites: bool = True  # add one visual site per taxel (rendered in group 3)
    camera: CameraConfig = field(default_factory=CameraConfig)


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(-1))
    return q


def add_taxel_sites(spec: mujoco.MjSpec, robot: Robot, thickness: float = 0.004) -> None:
    """One box site per pad on its link, centred on the pad, flat on the link surface."""
    t1, t2 = robot.layout.tangents()
    w, h = robot.layout.pad_size
    for k in range(robot.n_taxels):
        R = np.stack(
            [t1[k].numpy(), t2[k].numpy(), robot.layout.normals[k].numpy()], axis=1
        )  # columns: site x, y, z in the link frame
        spec.body(robot.layout.links[k]).add_site(
            name=f"{TAXEL_PREFIX}{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=robot.layout.positions[k].numpy(),
            quat=_quat_from_matrix(R),
            size=[w / 2, h / 2, thickness / 2],
            rgba=[1.0, 0.55, 0.1, 0.9],
            group=3,
        )


def build_spec(robot: Robot, cfg: SceneConfig) -> mujoco.MjSpec:
    """The scene as an ``MjSpec`` (compile with ``spec.compile()``)."""
    spec = mujoco.MjSpec.from_file(str(robot.xml_path))
    spec.modelname = "tactic_maze"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 0  # no MSAA: ~10x faster software rendering
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    for j, name in enumerate(robot.joint_names):
        spec.joint(name).armature = cfg.armature[j]
    for body in spec.bodies:
        if body.name:  # every body of the robot file belongs to the arm
            body.gravcomp = 1.0  # the Gen3 compensates its own weight
    if cfg.taxel_sites:
        add_taxel_sites(spec, robot)

    world = spec.worldbody
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=False,
        pos=[0, 0, 3],
        dir=[0.2, 0.1, -1],
        diffuse=[0.6, 0.6, 0.6],
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.1],
        rgba=[0.32, 0.34, 0.38, 1],
        contype=0,
        conaffinity=1,
    )
    c = cfg.camera
    # MuJoCo cameras look along their -z; x right, y up in the image. Looking down with the
    # image's up along base +x: camera x = base -y, camera y = base +x, camera z = base +z.
    R_cam = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T
    world.add_camera(name=CAMERA, pos=list(c.pos), quat=_quat_from_matrix(R_cam), fovy=c.fovy)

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
            rgba=[0.85, 0.2, 0.2, 1],
            contype=2,
            conaffinity=1,
            friction=[cfg.pole_friction, 0.005, 0.0001],
        )
    world.add_site(
        name=GOAL_SITE,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.02, 0, 0],
        rgba=[0.1, 0.9, 0.2, 0.6],
        group=4,
    )
    return spec


@dataclass
class SceneIndex:
    """Ids into a compiled scene, resolved once."""

    robot_qpos: np.ndarray  # (7,) qpos addresses of the arm joints
    robot_dof: np.ndarray  # (7,) dof addresses of the arm joints
    robot_bodies: np.ndarray  # body ids of the arm (for contact and segmentation)
    pole_mocap: np.ndarray  # (n_poles,) mocap ids of the pole bases
    pole_dof: np.ndarray  # (n_poles, 2) dof addresses of the pole hinges
    pole_qpos: np.ndarray  # (n_poles, 2) qpos addresses of the pole hinges
    pole_geoms: np.ndarray  # (n_poles,) geom ids of the poles
    camera: int
    goal_site: int
    geom_class: np.ndarray  # (ngeom,) segmentation class per geom id


def index_scene(model: mujoco.MjModel, robot: Robot, n_poles: int) -> SceneIndex:
    from tactic import keys

    jids = [model.joint(n).id for n in robot.joint_names]
    root = model.body("base").id
    robot_bodies = np.array(
        [b for b in range(model.nbody) if b == root or _has_ancestor(model, b, root)]
    )
    pole_geoms = np.array([model.geom(f"{POLE_PREFIX}{i}_geom").id for i in range(n_poles)])
    geom_class = np.full(model.ngeom, keys.BACKGROUND, dtype=np.int64)
    geom_class[np.isin(model.geom_bodyid, robot_bodies)] = keys.ROBOT
    geom_class[pole_geoms] = keys.OBJECT
    hinges = [[model.joint(f"{POLE_PREFIX}{i}_hinge_{t}").id for t in "xy"] for i in range(n_poles)]
    return SceneIndex(
        robot_qpos=model.jnt_qposadr[jids].copy(),
        robot_dof=model.jnt_dofadr[jids].copy(),
        robot_bodies=robot_bodies,
        pole_mocap=np.array(
            [model.body_mocapid[model.body(f"{POLE_PREFIX}{i}_base").id] for i in range(n_poles)]
        ),
        pole_dof=model.jnt_dofadr[np.array(hinges)].copy(),
        pole_qpos=model.jnt_qposadr[np.array(hinges)].copy(),
        pole_geoms=pole_geoms,
        camera=model.camera(CAMERA).id,
        goal_site=model.site(GOAL_SITE).id,
        geom_class=geom_class,
    )


def _has_ancestor(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False
