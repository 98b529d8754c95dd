"""The arm's MuJoCo scene, built with ``MjSpec``; tasks attach their props to it.

:func:`build_arm_spec` returns the scene every arm task shares, in the robot base frame
(the world frame; x forward, z up):

- the robot's own MJCF at the origin (for the Gen3, robosuite's Kinova3 model with its
  collision hulls; for the Panda, robosuite's Panda arm), with the robot description's joint
  armature and gravity compensation (:class:`~tactic.robots.Robot` ``armature`` and
  ``gravcomp``); the arm's geoms get ``conaffinity=0``, so links never collide with each
  other in simulation (the planner's learned self-collision term stands for that), as
  robosuite's Kinova3 file already has it;
- one visual box site per taxel pad (group 3, hidden from the observation camera);
- a floor plane (it collides with the arm only: ``contype=0``), one directional light
  without shadows and the observation camera ``overhead`` (straight down by default, or
  aimed at a point: :class:`CameraConfig`).

A task then adds its props (poles, a bed, a box...) to the returned spec, e.g.
``spec.worldbody.add_body(...)``, before the spec is compiled once per environment
(:class:`tactic.envs.arm.ArmEnv` calls the task's ``add_props`` hook). Props that move
between episodes should hang from mocap bodies so that resets never recompile the model or
the renderer. Collision convention: arm geoms have MuJoCo's default ``contype=1``; give
props ``contype=2, conaffinity=1`` to touch the arm but not each other or the floor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tactic import keys
from tactic.geometry import mat_to_quat
from tactic.robots import Robot

CAMERA = "overhead"
TAXEL_PREFIX = "taxel"


@dataclass
class CameraConfig:
    """The observation RGB-D camera (named ``overhead`` in the scene).

    By default the camera looks straight down from ``pos``; its image "up" points along the
    base's +x axis, so the robot appears at the bottom of the frame and the workspace above
    it. With ``lookat`` it looks from ``pos`` at that point instead, the image's up toward
    the base's +z (an oblique or front view).
    """

    pos: tuple[float, float, float] = (0.42, 0.0, 1.9)  # m, in the base frame
    fovy: float = 32.0  # deg, vertical field of view
    height: int = 64  # px
    width: int = 64  # px
    lookat: tuple[float, float, float] | None = None  # m, the point looked at; None: straight down


def camera_rotation(cfg: CameraConfig) -> np.ndarray:
    """The camera's MuJoCo frame (3, 3), columns x right, y up, z backward (it looks along -z).

    Straight down (``lookat`` None): x = base -y, y = base +x, z = base +z. Else z points from
    ``lookat`` back to ``pos``, x = forward x base z (horizontal, to the right), y = z x x.
    """
    if cfg.lookat is None:
        return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T
    forward = np.asarray(cfg.lookat, dtype=np.float64) - np.asarray(cfg.pos, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        raise ValueError("lookat straight below pos: leave lookat None for a downward camera")
    x /= np.linalg.norm(x)
    z = -forward
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass
class SceneConfig:
    """Physical constants of the arm's scene (a task's props have their own config)."""

    timestep: float = 0.001  # s, physics step (the paper's 1 kHz low-level controller)
    taxel_sites: bool = True  # add one visual site per taxel (rendered in group 3)
    camera: CameraConfig = field(default_factory=CameraConfig)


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
            quat=mat_to_quat(R),
            size=[w / 2, h / 2, thickness / 2],
            rgba=[1.0, 0.55, 0.1, 0.9],
            group=3,
        )


def add_hand_tool(
    spec: mujoco.MjSpec,
    robot: Robot,
    name: str,
    head: str,
    head_size: tuple[float, float, float],
    handle_length: float,
    head_mass: float,
    friction: float,
    handle_rgba: tuple[float, ...],
    head_rgba: tuple[float, ...],
) -> None:
    """A tool held by the hand: a handle of radius 12 mm along the hand's z axis and a box
    head (full ``head_size`` m) at its end, in a gravity-compensated body ``name`` (like the
    arm). Both geoms collide with the world but not with each other or the robot
    (``conaffinity`` 0); the head's sliding friction is ``friction``.
    """
    tool = spec.body(robot.ee_link).add_body(name=name, gravcomp=1.0)
    a, b, c = head_size
    tool.add_geom(name=f"{name}_handle", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[0.012, handle_length / 2, 0], pos=[0, 0, handle_length / 2],
                  mass=0.05, rgba=list(handle_rgba), contype=1, conaffinity=0)  # fmt: skip
    tool.add_geom(name=head, type=mujoco.mjtGeom.mjGEOM_BOX, size=[a / 2, b / 2, c / 2],
                  pos=[0, 0, handle_length + c / 2], mass=head_mass, rgba=list(head_rgba),
                  contype=1, conaffinity=0, friction=[friction, 0.005, 0.0001])  # fmt: skip


def build_arm_spec(robot: Robot, cfg: SceneConfig) -> mujoco.MjSpec:
    """The arm's scene as an ``MjSpec``: robot, taxel sites, floor, light, camera.

    Attach task props to the returned spec, then compile it with ``spec.compile()``.
    """
    spec = mujoco.MjSpec.from_file(str(robot.xml_path))
    spec.modelname = f"tactic_{robot.name}"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 0  # no MSAA: ~10x faster software rendering
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    for j, name in enumerate(robot.joint_names):
        spec.joint(name).armature = robot.armature[j]
    for geom in spec.geoms:  # only the robot's so far: its links never touch each other
        geom.conaffinity = 0
    if robot.gravcomp:
        for body in spec.bodies:
            if body.name:  # every named body of the robot file belongs to the arm
                body.gravcomp = 1.0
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
    # MuJoCo cameras look along their -z; x right, y up in the image (camera_rotation)
    quat = mat_to_quat(camera_rotation(c))
    world.add_camera(name=CAMERA, pos=list(c.pos), quat=quat, fovy=c.fovy)
    return spec


@dataclass
class ArmIndex:
    """Ids of the arm's parts in a compiled scene, resolved once.

    A task with props extends it (a dataclass subclass) with the ids of its own bodies.
    """

    robot_qpos: np.ndarray  # (n,) qpos addresses of the arm joints
    robot_dof: np.ndarray  # (n,) dof addresses of the arm joints
    robot_bodies: np.ndarray  # body ids of the arm (for contact and segmentation)
    actuators: np.ndarray  # (n,) actuator ids driving the arm joints, base to hand
    taxel_sites: np.ndarray  # (N_s,) site ids of the taxel pads (-1 without taxel sites)
    ee_body: int  # body id of the end-effector frame
    camera: int  # id of the overhead camera
    geom_class: np.ndarray  # (ngeom,) segmentation class per geom id (tactic.keys)


def index_arm(
    model: mujoco.MjModel, robot: Robot, object_geoms: np.ndarray | None = None
) -> ArmIndex:
    """Resolve the arm's ids in ``model``; ``object_geoms`` are segmented as ``keys.OBJECT``."""
    jids = [model.joint(n).id for n in robot.joint_names]
    root = model.body("base").id
    robot_bodies = np.array(
        [b for b in range(model.nbody) if b == root or has_ancestor(model, b, root)]
    )
    geom_class = np.full(model.ngeom, keys.BACKGROUND, dtype=np.int64)
    geom_class[np.isin(model.geom_bodyid, robot_bodies)] = keys.ROBOT
    if object_geoms is not None:
        geom_class[np.asarray(object_geoms, dtype=np.int64)] = keys.OBJECT
    act = model.actuator_trnid[:, 0]
    actuators = np.array([int(np.flatnonzero(act == j)[0]) for j in jids])
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{TAXEL_PREFIX}{k}")
             for k in range(robot.n_taxels)]  # fmt: skip
    return ArmIndex(
        robot_qpos=model.jnt_qposadr[jids].copy(),
        robot_dof=model.jnt_dofadr[jids].copy(),
        robot_bodies=robot_bodies,
        actuators=actuators,
        taxel_sites=np.array(sites),
        ee_body=model.body(robot.ee_link).id,
        camera=model.camera(CAMERA).id,
        geom_class=geom_class,
    )


def compile_arm_scene(
    robot: Robot, cfg: SceneConfig | None = None
) -> tuple[mujoco.MjModel, mujoco.MjData, ArmIndex]:
    """The arm's scene alone, compiled: model, a fresh data and its :class:`ArmIndex`."""
    model = build_arm_spec(robot, cfg or SceneConfig()).compile()
    return model, mujoco.MjData(model), index_arm(model, robot)


def has_ancestor(model: mujoco.MjModel, body: int, root: int) -> bool:
    """Whether ``body`` is ``root`` or hangs below it in ``model``'s kinematic tree."""
    while body != 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False
