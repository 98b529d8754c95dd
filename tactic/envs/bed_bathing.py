"""Bed Bathing: a wheelchair-mounted arm wipes the forearm and upper arm of a person in bed.

The paper's second simulated task ("a wheelchair-mounted arm performs a sponge-wiping task on
a user lying in a hospital bed"; its scene was RCareWorld), built in MuJoCo on
:class:`~tactic.envs.arm.ArmEnv` with the Maze's robot and skin (the Kinova Gen3 with the
168-pad ``sim`` skin). Parameters, their reasons and the measured behaviour are in
docs/tasks.md.

Scene (robot base frame = world frame; x toward the bed, y along it, head end at +y):

- a **wheelchair** under the arm's base (drawn only: it collides with nothing) and the floor
  ``base_height`` below the base;
- a **hospital bed** on one mocap body: frame and mattress (boxes) and a side rail (a panel)
  on the robot's side, beside the person's arm; mattress and rail touch the arm (rigid);
- a **person** lying on their back, head toward +y, built from ellipsoids, capsules and a
  sphere (torso, pelvis, neck, head, arms, hands, thighs, shins). Each segment hangs from its
  own mocap anchor by three spring-loaded slide joints: vertical ``k_tissue`` (mattress and
  soft tissue lumped: pressing a limb down by delta pushes back with ``k_tissue * delta``, up to
  ``tissue_travel``, where it bottoms out) and lateral ``k_lateral``; gravity is compensated
  (the mattress carries the weight), so the springs rest at the drawn pose. Person geoms
  touch the arm only (never the bed or each other), which keeps the contact list short;
- a **sponge tool** on the hand: a short handle and a box sponge, ``tool_length`` from the
  hand frame to the sponge face along the hand's z axis. The tool belongs to the arm (it
  moves with the hand, is segmented as robot, the planners' collision checks include it) but
  no taxel covers it: its contacts with the person are the task's wiping signal, not skin
  readings (:meth:`tool_contacts`); bumping the bed with it is an unsensed contact.

The wipe path: ``n_wipe`` points along the top of the person's right forearm and upper arm
(the arm nearer the robot), from the wrist toward the shoulder (distal to proximal, as a bed
bath is given), on the side of the limb turned ``wipe_tilt`` toward the robot. The hand's
target for point k is the pose that puts the sponge face flat on the skin at the point,
pressed ``press_depth`` below the resting surface, the sponge's long side along the path.
The goal is a sequence of subgoals: first the *approach* (the sponge over the first point,
higher than the rail), then the first wipe point not yet covered. The goal entries are the
active subgoal's: ``keys.GOAL_POS``/``GOAL_QUAT`` (the hand's target) and ``keys.GOAL_Q`` (an
IK solution), so every controller that follows a goal pose or configuration follows the path;
``keys.GOAL_WIPE_POINTS`` (the whole path) and ``keys.GOAL_WIPE_DONE`` (which points are
covered) expose the sequence itself.

A point is covered at a control step when the sponge presses the wiped limb with a normal
force inside the wipe band ``[f_min, F_safe]`` (enough to wipe, at most the comfort limit)
and the point (carried by its limb as the limb sinks) lies under the sponge's face: inside
its rectangle and within ``cover_depth`` of its plane
(:func:`tactic.eval.metrics.wipe_coverage`). Success:
``success_coverage`` of the points covered within ``max_steps``. Per step the task reports
``keys.WIPE_COVERAGE``, ``keys.TOOL_FORCE`` (sponge on the person), ``keys.PERSON_FORCE``
(the largest normal force any one robot body, link or tool, exerts on the person) and
``keys.PERSON_FORCE_VIOLATION`` (that force above F_safe), beside the skin's own
``force_violation``.

Layouts vary by seed (:meth:`BedBathingEnv.sample_layout`): where the wheelchair stands
beside the bed (bed distance, shift along the bed, yaw, mattress height, rail height), where
the person lies on the mattress and how their right arm rests (shoulder abduction, elbow
flexion), the wipe tilt and the start posture (the arm stowed along the wheelchair); a
layout is kept only if every subgoal has an IK solution that touches neither the bed nor the
rail (each wipe point's continuing the previous one) and, with ``blocked_reach``, the
straight joint-space motion from the start to the first subgoal runs into the rail.

Registered as ``"bed-bathing"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import mujoco
import numpy as np
import torch
from torchrl.data import Categorical, Unbounded

from tactic import keys
from tactic.envs.arm import ENVS, ArmConfig, ArmEnv, PlanningScene
from tactic.envs.scene import ArmIndex, CameraConfig, SceneConfig, add_hand_tool
from tactic.eval.metrics import wipe_coverage
from tactic.geometry import mat_to_quat, rotation_angle
from tactic.robots import Robot

_D = math.pi / 180
BED = "bed"
PERSON_PREFIX = "person_"
TOOL = "sponge_tool"
SPONGE = "sponge"
WIPED = ("r_forearm", "r_upper_arm")  # the segments the wipe path runs over, wrist first
_SKIN_RGBA = (0.87, 0.68, 0.55, 1.0)
_GOWN_RGBA = (0.55, 0.72, 0.85, 1.0)
_MATTRESS_RGBA = (0.93, 0.93, 0.9, 1.0)
_METAL_RGBA = (0.55, 0.57, 0.6, 1.0)
_CHAIR_RGBA = (0.12, 0.13, 0.15, 1.0)
_SPONGE_RGBA = (0.98, 0.85, 0.25, 1.0)


@dataclass(frozen=True)
class Segment:
    """One body part of the person: a capsule from ``a`` to ``b`` of ``radius`` (a sphere at
    ``a`` when ``b`` is None; an ellipsoid at ``a`` with semi-axes ``ellipsoid`` when given),
    lying on the mattress.

    ``a``/``b`` are (x, y) in the person frame: origin on the mattress top under the middle
    of the shoulders, x toward the person's left (away from the robot), y toward the head;
    the segment's axis lies ``radius`` above the mattress (it rests on it).
    """

    name: str
    radius: float  # m (an ellipsoid's: its vertical semi-axis)
    a: tuple[float, float]  # m
    b: tuple[float, float] | None  # m; None: a sphere (or an ellipsoid) at a
    mass: float  # kg
    gown: bool = False  # drawn in the gown's colour (else skin)
    ellipsoid: tuple[float, float, float] | None = None  # m, semi-axes along x, y, z


# an adult of about 1.8 m (segment lengths and girths of the 50th percentile, rounded); the
# right arm (toward -x, the robot's side) is posed per layout, so its entries here are the
# lengths only (a: (0, 0), b: (0, -length))
PERSON: tuple[Segment, ...] = (
    Segment("head", 0.095, (0.0, 0.25), None, 5.0),
    Segment("neck", 0.05, (0.0, 0.04), (0.0, 0.17), 1.0),
    Segment("torso", 0.11, (0.0, -0.24), None, 26.0, gown=True, ellipsoid=(0.18, 0.3, 0.11)),
    Segment("pelvis", 0.1, (0.0, -0.53), None, 12.0, gown=True, ellipsoid=(0.17, 0.13, 0.1)),
    Segment("l_upper_arm", 0.045, (0.2, -0.02), (0.26, -0.3), 2.0, gown=True),
    Segment("l_forearm", 0.037, (0.26, -0.3), (0.29, -0.55), 1.2),
    Segment("l_hand", 0.03, (0.29, -0.57), (0.3, -0.65), 0.4),
    Segment("l_thigh", 0.075, (0.09, -0.58), (0.1, -1.0), 8.0, gown=True),
    Segment("r_thigh", 0.075, (-0.09, -0.58), (-0.1, -1.0), 8.0, gown=True),
    Segment("l_shin", 0.055, (0.1, -1.0), (0.1, -1.4), 3.5),
    Segment("r_shin", 0.055, (-0.1, -1.0), (-0.1, -1.4), 3.5),
    Segment("r_upper_arm", 0.045, (0.0, 0.0), (0.0, -0.29), 2.0),
    Segment("r_forearm", 0.037, (0.0, 0.0), (0.0, -0.26), 1.2),
    Segment("r_hand", 0.03, (0.0, 0.0), (0.0, -0.09), 0.4),
)
_RIGHT_SHOULDER = (-0.2, -0.02)  # m, person frame: where the right upper arm starts


@dataclass
class BedSceneConfig(SceneConfig):
    """The arm's scene plus the bed, the person, the wheelchair and the sponge tool."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    base_height: float = 0.55  # m, arm base above the floor (mounted on a wheelchair's side)
    bed_length: float = 2.0  # m
    bed_width: float = 0.9  # m
    mattress_thickness: float = 0.15  # m
    rail_length: float = 1.0  # m, the rail on the robot's side, beside the person's arm
    rail_inset: float = 0.03  # m, rail centre inside the bed's edge
    rail_thickness: float = 0.025  # m
    rail_panel: float = 0.45  # m, the panel's full height (its foot is hidden in the bed)
    rail_offset: float = -0.15  # m, rail centre from the shoulders toward the head (y): -0.15,
    # toward the feet
    # lumped mattress + soft tissue under each segment, N/m: 1 cm of pressing is 3 N
    k_tissue: float = 300.0
    k_lateral: float = 1500.0  # N/m, sideways give of a segment (skin shear, mattress)
    tissue_damping: float = 40.0  # N s/m per slide joint (a forearm: damping ratio ~1)
    tissue_travel: float = 0.05  # m, how far a segment sinks before it bottoms out (15 N)
    lateral_travel: float = 0.02  # m, each way
    person_friction: float = 0.3  # wet skin
    # contact of the person's geoms (MuJoCo solref/solimp): a 2 cm-wide impedance ramp from
    # 0.5 to 0.95 gives a soft onset; the spring above is the compliance that matters
    person_solref: tuple[float, float] = (0.02, 1.0)
    person_solimp: tuple[float, float, float] = (0.5, 0.95, 0.02)
    handle_length: float = 0.05  # m, hand frame to the sponge's back face
    sponge_size: tuple[float, float, float] = (0.07, 0.05, 0.03)  # m: along path, across, thick
    sponge_friction: float = 0.3


@dataclass
class BedBathingConfig(ArmConfig):
    """Everything that defines a Bed Bathing environment; the defaults are the benchmark."""

    scene: BedSceneConfig = field(default_factory=BedSceneConfig)
    skin_layout: str | None = "sim"  # the Maze's simulated skin (168 pads)
    max_steps: int = 1800  # 45 s episodes (the paper's bed-based episodes average ~45 s)
    checkpoints: str | None = "bed-bathing"  # checkpoint subfolder of this task's models
    # ---- layout ranges (uniform, per seed)
    bed_gap: tuple[float, float] = (0.12, 0.22)  # m, base to the bed's near edge (x)
    bed_shift: tuple[float, float] = (-0.1, 0.1)  # m, the bed along y (person and rail with it)
    bed_yaw: tuple[float, float] = (-8 * _D, 8 * _D)  # rad, bed axis against the base's y axis
    mattress_height: tuple[float, float] = (0.1, 0.2)  # m, mattress top above the arm base
    rail_height: tuple[float, float] = (0.22, 0.34)  # m, rail top above the mattress
    person_x: tuple[float, float] = (0.45, 0.55)  # m, person's midline from the near edge
    person_y: tuple[float, float] = (0.05, 0.25)  # m, shoulders' y in the bed frame at shift 0
    abduction: tuple[float, float] = (10 * _D, 30 * _D)  # rad, right upper arm off the body
    # the forearm turned back toward the body by this fraction of the abduction (so that the
    # hand stays off the hip)
    elbow: tuple[float, float] = (0.0, 1.0)
    # the arm stowed along the wheelchair's side: the Gen3's retracted posture (the robot's
    # home), base turned -90 deg
    q_start_nominal: tuple[float, ...] = (-90 * _D, -20 * _D, 180 * _D, -130 * _D, 0.0,
                                          -30 * _D, 90 * _D)  # fmt: skip
    start_spread: float = 10 * _D  # rad, per joint
    # ---- the wipe
    n_wipe: int = 10  # wipe points along the path
    wipe_from: float = 0.04  # m, first point from the wrist end of the forearm
    wipe_to: float = 0.09  # m, last point short of the shoulder end of the upper arm
    press_depth: float = 0.015  # m, the hand's target presses the sponge this far into the skin
    # rad, the wipe points' normal tilted from straight up toward the robot's side (the arm is
    # round: the sponge meets it on its upper, caregiver-facing side)
    wipe_tilt: tuple[float, float] = (0.0, 20 * _D)
    # m, a point under the sponge's face this close to its plane is wiped (the sponge is soft)
    cover_depth: float = 0.02
    success_coverage: float = 0.8  # fraction of the points to cover
    # keep only layouts whose straight joint-space motion from the start to the first subgoal
    # (the approach over the first wipe point) runs the arm or its tool into the rail: the
    # Maze's blocker, here
    blocked_reach: bool = True
    max_layout_tries: int = 50  # layouts drawn per reset until one has a valid IK chain
    # the approach subgoal: the sponge over the first wipe point, this much higher than the
    # rail's top (and at least approach_min off the skin); reached within approach_tol
    approach_clearance: float = 0.05  # m
    approach_min: float = 0.08  # m
    approach_tol: tuple[float, float] = (0.04, 0.35)  # m, rad (the Maze's success tolerance)
    ik_seeds: int = 10  # IK seeds around the start for the first wipe point (each side)
    chain_tries: int = 4  # first-point IK solutions tried as the start of a chain
    max_joint_step: float = 0.8  # rad, largest joint change between two wipe points' IK


@dataclass
class BedBathingIndex(ArmIndex):
    """The arm's ids plus those of the bed, the person and the tool."""

    bed_mocap: int
    person_mocap: np.ndarray  # (n_segments,) mocap ids of the segment anchors
    person_bodies: np.ndarray  # (n_segments,) body ids of the (sprung) segments
    person_geoms: np.ndarray  # (n_segments,) geom ids
    person_qpos: np.ndarray  # (n_segments, 3) qpos addresses of the slide joints (x, y, z)
    person_dof: np.ndarray  # (n_segments, 3) dof addresses
    wiped_geoms: np.ndarray  # geom ids of the wiped limb (forearm, upper arm: WIPED)
    wiped_bodies: np.ndarray  # their body ids
    wiped_anchors: np.ndarray  # the mocap ids of their anchors
    bed_geoms: np.ndarray  # geom ids of the mattress and the rail (rigid)
    tool_body: int
    sponge_geom: int


# ---------------------------------------------------------------------------------- scene
def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _yaw_mat(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_X_TO_Z = [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]  # capsule axis along x


def add_bed(spec: mujoco.MjSpec, cfg: BedSceneConfig) -> None:
    """The bed on one mocap body (origin: mattress top, near edge, middle of the rail)."""
    L, W, T = cfg.bed_length, cfg.bed_width, cfg.mattress_thickness
    bed = spec.worldbody.add_body(name=BED, mocap=True, pos=[3.0, 0.0, 0.0])
    box = mujoco.mjtGeom.mjGEOM_BOX
    touch = dict(contype=2, conaffinity=1)
    drawn = dict(contype=0, conaffinity=0)
    # the bed's long axis is y; its frame origin sits on the near edge (x = 0), at the
    # mattress top (z = 0); the whole bed is shifted along y per layout
    bed.add_geom(name=f"{BED}_mattress", type=box, size=[W / 2, L / 2, T / 2],
                 pos=[W / 2, -0.35, -T / 2], rgba=list(_MATTRESS_RGBA), **touch)  # fmt: skip
    bed.add_geom(name=f"{BED}_frame", type=box, size=[W / 2 + 0.02, L / 2 + 0.02, 0.06],
                 pos=[W / 2, -0.35, -T - 0.06], rgba=list(_METAL_RGBA), **drawn)  # fmt: skip
    bed.add_geom(name=f"{BED}_headboard", type=box, size=[W / 2, 0.02, 0.25],
                 pos=[W / 2, -0.35 + L / 2 + 0.02, 0.0], rgba=list(_METAL_RGBA),
                 **drawn)  # fmt: skip
    for side in (-1, 1):  # legs, down to the floor region
        for end in (-1, 1):
            bed.add_geom(type=box, size=[0.025, 0.025, 0.25], rgba=list(_METAL_RGBA),
                         pos=[W / 2 + side * (W / 2 - 0.05), -0.35 + end * (L / 2 - 0.05),
                              -T - 0.35], **drawn)  # fmt: skip
    # the rail: a panel along the near edge; its height is set per layout by moving it up
    # or down (its compiled size fixes the collision bounds), the foot sunk into the bed
    t, H = cfg.rail_thickness, cfg.rail_panel
    bed.add_geom(name=f"{BED}_rail", type=box, size=[t / 2, cfg.rail_length / 2, H / 2],
                 pos=[cfg.rail_inset, 0.0, 0.3 - H / 2], rgba=list(_METAL_RGBA),
                 **touch)  # fmt: skip


def add_person(spec: mujoco.MjSpec, cfg: BedSceneConfig) -> None:
    """Every :data:`PERSON` segment on a mocap anchor, on three sprung slide joints."""
    world = spec.worldbody
    for i, seg in enumerate(PERSON):
        name = PERSON_PREFIX + seg.name
        anchor = world.add_body(name=f"{name}_anchor", mocap=True, pos=[3.0 + i, 3.0, 0.0])
        body = anchor.add_body(name=name, gravcomp=1.0)
        for axis, tag, k, travel in (
            ([1, 0, 0], "x", cfg.k_lateral, (-cfg.lateral_travel, cfg.lateral_travel)),
            ([0, 1, 0], "y", cfg.k_lateral, (-cfg.lateral_travel, cfg.lateral_travel)),
            ([0, 0, 1], "z", cfg.k_tissue, (-cfg.tissue_travel, 0.01)),
        ):
            body.add_joint(name=f"{name}_{tag}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                           stiffness=k, damping=cfg.tissue_damping, range=list(travel),
                           limited=True)  # fmt: skip
        common = dict(
            name=name,
            mass=seg.mass,
            rgba=list(_GOWN_RGBA if seg.gown else _SKIN_RGBA),
            contype=2,
            conaffinity=1,
            friction=[cfg.person_friction, 0.005, 0.0001],
            solref=list(cfg.person_solref),
            solimp=[*cfg.person_solimp, 0.5, 2.0],
        )
        if seg.ellipsoid is not None:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=list(seg.ellipsoid),
                          **common)  # fmt: skip
        elif seg.b is None:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[seg.radius, 0, 0], **common)
        else:
            half = 0.5 * math.dist(seg.a, seg.b)
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[seg.radius, half, 0],
                          quat=_X_TO_Z, **common)  # fmt: skip


def add_wheelchair(spec: mujoco.MjSpec, cfg: BedSceneConfig) -> None:
    """A wheelchair under the arm's base, drawn only (it collides with nothing)."""
    world, h = spec.worldbody, cfg.base_height
    drawn = dict(contype=0, conaffinity=0, rgba=list(_CHAIR_RGBA))
    box, cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
    # the chair faces +y beside the bed; the arm sits on its bed-side front corner
    world.add_geom(name="wheelchair_mount", type=box, size=[0.06, 0.06, (h - 0.05) / 2],
                   pos=[0.0, 0.0, -(h + 0.05) / 2], **drawn)  # fmt: skip
    world.add_geom(name="wheelchair_seat", type=box, size=[0.24, 0.23, 0.03],
                   pos=[-0.3, -0.12, -0.1], **drawn)  # fmt: skip
    world.add_geom(name="wheelchair_back", type=box, size=[0.24, 0.03, 0.28],
                   pos=[-0.3, -0.37, 0.15], **drawn)  # fmt: skip
    for x in (-0.58, -0.02):
        world.add_geom(type=cyl, size=[0.3, 0.015, 0], pos=[x, -0.2, -h + 0.3],
                       quat=[math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0],
                       **drawn)  # fmt: skip


def add_tool(spec: mujoco.MjSpec, robot: Robot, cfg: BedSceneConfig) -> None:
    """The sponge on a handle along the hand's z axis (gravity-compensated, like the arm)."""
    add_hand_tool(spec, robot, TOOL, SPONGE, cfg.sponge_size, cfg.handle_length, head_mass=0.03,
                  friction=cfg.sponge_friction, handle_rgba=_METAL_RGBA,
                  head_rgba=_SPONGE_RGBA)  # fmt: skip


def tool_length(cfg: BedSceneConfig) -> float:
    """m, from the hand frame to the sponge's face along the hand's z axis."""
    return cfg.handle_length + cfg.sponge_size[2]


# ---------------------------------------------------------------------------------- layout
def right_arm(abduction: float, elbow: float) -> dict[str, tuple[tuple, tuple]]:
    """Person-frame (x, y) ends of the right upper arm, forearm and hand.

    The upper arm leaves the shoulder toward the feet, turned ``abduction`` rad away from the
    body (toward -x); the forearm is turned back toward the body by ``elbow`` rad; the hand
    continues the forearm.
    """
    lengths = {s.name: math.dist(s.a, s.b) for s in PERSON if s.name.startswith("r_") and s.b}
    s = np.asarray(_RIGHT_SHOULDER)
    d1 = np.array([-math.sin(abduction), -math.cos(abduction)])
    e = s + lengths["r_upper_arm"] * d1
    d2 = np.array([-math.sin(abduction - elbow), -math.cos(abduction - elbow)])
    w = e + lengths["r_forearm"] * d2
    h = w + lengths["r_hand"] * d2
    return {"r_upper_arm": (tuple(s), tuple(e)), "r_forearm": (tuple(e), tuple(w)),
            "r_hand": (tuple(w), tuple(h))}  # fmt: skip


def wipe_path(
    ends: dict[str, tuple[tuple, tuple]],
    radii: dict[str, float],
    n: int,
    start: float,
    stop: float,
    tilt: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``n`` wipe points on the forearm then the upper arm: points, normals and tangents,
    each (n, 3), in the person frame, and the segment of each (n,): its index in
    :data:`WIPED` (0 forearm, 1 upper arm).

    From ``start`` m past the wrist end of the forearm to ``stop`` m short of the shoulder end
    of the upper arm, evenly spaced in arc length along the two segments' axes (which lie
    ``radius`` above the mattress). Each point is on its segment's surface where the outward
    normal is tilted ``tilt`` rad from straight up toward the body's right (-x, the robot's
    side): the sponge meets the arm from above and a little from the caregiver's side. The
    tangent points from the wrist toward the shoulder.

    Examples:
        >>> ends = right_arm(0.0, 0.0)
        >>> radii = {"r_forearm": 0.037, "r_upper_arm": 0.045}
        >>> p, nrm, t, seg = wipe_path(ends, radii, 3, 0.04, 0.09)
        >>> p[:, 2].round(3).tolist(), nrm[0].tolist(), t[0].tolist(), seg.tolist()
        ([0.074, 0.074, 0.09], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0, 0, 1])
    """
    e_fa, w = (np.asarray(p, dtype=np.float64) for p in ends["r_forearm"])
    s, e_ua = (np.asarray(p, dtype=np.float64) for p in ends["r_upper_arm"])
    legs = [("r_forearm", w, e_fa), ("r_upper_arm", e_ua, s)]  # wrist -> elbow -> shoulder
    lengths = [float(np.linalg.norm(b - a)) for _, a, b in legs]
    arc = np.linspace(start, sum(lengths) - stop, n)
    pts, nrm, tan = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    seg = np.zeros(n, dtype=np.int64)
    for k, u in enumerate(arc):
        leg = seg[k] = 0 if u <= lengths[0] else 1
        name, a, b = legs[leg]
        along = u - (0.0 if leg == 0 else lengths[0])
        d = (b - a) / lengths[leg]
        side = np.array([-d[1], d[0], 0.0])  # horizontal, perpendicular to the axis
        if side[0] > 0:
            side = -side  # toward the body's right (-x)
        r = radii[name]
        nrm[k] = math.cos(tilt) * np.array([0.0, 0.0, 1.0]) + math.sin(tilt) * side
        pts[k] = np.array([*(a + along * d), r]) + r * nrm[k]
        tan[k] = [*d, 0.0]
    return pts, nrm, tan, seg


class BedBathingEnv(ArmEnv):
    """Bed Bathing as a torchrl environment producing the keys of :mod:`tactic.keys`.

    Args:
        cfg: task configuration.
        seed: seed of the layout stream (``set_seed`` re-seeds it).
        robot: a loaded robot (``load_robot(cfg.robot, skin=cfg.skin_layout)`` when None).
        device: torch device of the produced tensors.

    Attributes (besides :class:`~tactic.envs.arm.ArmEnv`'s): ``wipe_points`` (K, 3) the wipe
    path on the resting skin and ``wipe_normals`` (K, 3); the subgoals, the approach then the
    K wipe points: the hand's targets ``subgoal_pos`` (K + 1, 3) and ``subgoal_rot``
    (K + 1, 3, 3) and their IK solutions ``subgoal_q`` (K + 1, n); ``covered`` (K,) bool;
    ``active`` the active subgoal (0: the approach) and its target ``goal_pos``/``goal_rot``/
    ``goal_q``; the last step's ``tool_force`` and ``person_force`` (N).

    Examples:
        >>> from tactic.envs import make
        >>> env = make("bed-bathing", seed=0, images=False)
        >>> td = env.reset()
        >>> td["goal", "wipe_points"].shape, td["info", "wipe_coverage"].item()
        (torch.Size([10, 3]), 0.0)
        >>> env.task.checkpoints, env.task.n_taxels
        ('bed-bathing', 168)
    """

    task_name = "bed-bathing"
    cfg: BedBathingConfig
    ix: BedBathingIndex

    def __init__(
        self,
        cfg: BedBathingConfig | None = None,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        cfg = cfg or BedBathingConfig()
        if cfg.n_wipe < 2:
            raise ValueError(f"n_wipe must be at least 2, got {cfg.n_wipe}")
        self._n_wipe = cfg.n_wipe  # the goal spec is built inside super().__init__
        super().__init__(cfg, seed=seed, robot=robot, device=device)
        K, n = cfg.n_wipe, self.robot.n_dof
        self.wipe_points = np.zeros((K, 3))
        self.wipe_normals = np.tile([0.0, 0.0, 1.0], (K, 1))
        self.subgoal_pos = np.zeros((K + 1, 3))
        self.subgoal_rot = np.tile(np.eye(3), (K + 1, 1, 1))
        self.subgoal_q = np.zeros((K + 1, n))
        self.covered = np.zeros(K, dtype=bool)
        self._set_active(0)
        self.tool_force = 0.0
        self.person_force = 0.0
        self._robot_of_body = np.zeros(self.model.nbody, bool)
        self._robot_of_body[self.ix.robot_bodies] = True
        self._is_person = np.zeros(self.model.ngeom, bool)
        self._is_person[self.ix.person_geoms] = True
        self._is_wiped = np.zeros(self.model.ngeom, bool)
        self._is_wiped[self.ix.wiped_geoms] = True
        self._force6 = np.zeros(6)
        self._wipe_bodies = np.zeros(K, dtype=np.int64)
        self._wipe_anchors = np.zeros(K, dtype=np.int64)

    # ------------------------------------------------------------------ scene hooks
    def add_props(self, spec: mujoco.MjSpec) -> None:
        sc = self.cfg.scene
        spec.modelname = "tactic_bed_bathing"
        spec.geom("floor").pos = [0.0, 0.0, -sc.base_height]
        add_wheelchair(spec, sc)
        add_bed(spec, sc)
        add_person(spec, sc)
        add_tool(spec, self.robot, sc)

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        bed = [model.geom(f"{BED}_{n}").id for n in ("mattress", "rail")]
        person = [model.geom(PERSON_PREFIX + s.name).id for s in PERSON]
        return np.array(bed + person)

    def tool_contacts(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """The sponge tool on the person: the wipe, read by the task (its other contacts,
        with the bed, are unsensed contacts of the arm)."""
        person = [model.geom(PERSON_PREFIX + s.name).id for s in PERSON]
        return np.array([model.body(TOOL).id]), np.array(person)

    def index_scene(self, model: mujoco.MjModel) -> BedBathingIndex:
        arm = super().index_scene(model)
        names = [PERSON_PREFIX + s.name for s in PERSON]
        joints = np.array([[model.joint(f"{n}_{t}").id for t in "xyz"] for n in names])
        anchors = np.array([model.body(f"{n}_anchor").id for n in names])
        return BedBathingIndex(
            **vars(arm),
            bed_mocap=int(model.body_mocapid[model.body(BED).id]),
            person_mocap=model.body_mocapid[anchors].copy(),
            person_bodies=np.array([model.body(n).id for n in names]),
            person_geoms=np.array([model.geom(n).id for n in names]),
            person_qpos=model.jnt_qposadr[joints].copy(),
            person_dof=model.jnt_dofadr[joints].copy(),
            wiped_geoms=np.array([model.geom(PERSON_PREFIX + n).id for n in WIPED]),
            wiped_bodies=np.array([model.body(PERSON_PREFIX + n).id for n in WIPED]),
            wiped_anchors=np.array(
                [model.body_mocapid[model.body(f"{PERSON_PREFIX}{n}_anchor").id] for n in WIPED]
            ),
            bed_geoms=np.array([model.geom(f"{BED}_{n}").id for n in ("mattress", "rail")]),
            tool_body=model.body(TOOL).id,
            sponge_geom=model.geom(SPONGE).id,
        )

    def planning_scene(self) -> PlanningScene:
        """The bed and the person at rest; the person is pressable (a linear spring of
        ``k_tissue``), the bed and the rail are rigid."""
        scene = super().planning_scene()
        scene.spring_geoms = np.asarray(self.ix.person_geoms).copy()
        scene.spring_stiffness = float(self.cfg.scene.k_tissue)
        return scene

    # ------------------------------------------------------------------ layout
    def sample_layout(self, rng: np.random.Generator) -> dict:
        """Draw layouts until one has a valid IK chain along the subgoals, a start free of
        contact and (``blocked_reach``) a straight joint-space motion from the start to the
        first subgoal (the approach) that runs into the bed; deterministic in ``rng``. See
        the module docstring for what varies."""
        c = self.cfg
        for attempt in range(c.max_layout_tries):
            lay = self._draw_layout(rng)
            lay["attempt"] = attempt
            self._pose_props(lay)
            if not self._start_is_free(lay["q_start"]):
                continue

            def blocked(qa: np.ndarray, q0: np.ndarray = lay["q_start"]) -> bool:
                hit = self.line_contacts(q0, qa)
                return hit["bed"] or hit["tool_bed"]

            q = self._solve_wipe_chain(lay, rng, accept=blocked if c.blocked_reach else None)
            if q is None:
                continue
            lay["q_subgoals"] = q
            lay["q_goal"] = q[0].copy()
            return lay
        raise RuntimeError(
            f"no Bed Bathing layout in {c.max_layout_tries} draws with a valid IK chain (and, "
            "with blocked_reach, a straight reach that touches the rail); the layout ranges of "
            "BedBathingConfig leave the wipe path out of the arm's reach"
        )

    def _draw_layout(self, rng: np.random.Generator) -> dict:
        c = self.cfg
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        lay = {
            "bed_gap": u(c.bed_gap),
            "bed_shift": u(c.bed_shift),
            "bed_yaw": u(c.bed_yaw),
            "mattress_z": u(c.mattress_height),
            "rail_height": u(c.rail_height),
            "person_x": u(c.person_x),
            "person_y": u(c.person_y),
            "abduction": u(c.abduction),
        }
        lay["elbow"] = u(c.elbow) * lay["abduction"]
        n = self.robot.n_dof
        q0 = np.asarray(c.q_start_nominal) + rng.uniform(-1, 1, n) * c.start_spread
        lay["q_start"] = np.clip(q0, self.robot.q_min.numpy(), self.robot.q_max.numpy())
        # bed frame: origin on the near edge at the mattress top, y along the bed
        R = _yaw_mat(lay["bed_yaw"])
        origin = np.array([lay["bed_gap"], lay["bed_shift"], lay["mattress_z"]])
        lay["bed_pos"], lay["bed_rot"] = origin, R
        # person frame in the bed frame: a shift only
        p_origin = np.array([lay["person_x"], lay["person_y"], 0.0])
        arm = right_arm(lay["abduction"], lay["elbow"])
        seg_pos, seg_yaw = np.zeros((len(PERSON), 3)), np.zeros(len(PERSON))
        for i, seg in enumerate(PERSON):
            a, b = arm.get(seg.name, (seg.a, seg.b))
            a = np.asarray(a)
            mid = a if b is None else 0.5 * (a + np.asarray(b))
            yaw = 0.0 if b is None else math.atan2(b[1] - a[1], b[0] - a[0])
            local = p_origin + [mid[0], mid[1], seg.radius]
            seg_pos[i] = origin + R @ local
            seg_yaw[i] = lay["bed_yaw"] + yaw
        lay["segment_pos"], lay["segment_yaw"] = seg_pos, seg_yaw
        radii = {s.name: s.radius for s in PERSON}
        lay["tilt"] = u(c.wipe_tilt)
        pts, nrm, tan, seg = wipe_path(arm, radii, c.n_wipe, c.wipe_from, c.wipe_to, lay["tilt"])
        lay["wipe_segment"] = seg
        lay["wipe_points"] = origin + (p_origin + pts) @ R.T
        lay["wipe_normals"] = nrm @ R.T
        lay["wipe_tangents"] = tan @ R.T
        return lay

    def _pose_props(self, lay: dict) -> None:
        """Place the bed, the rail and the person of ``lay``, at rest."""
        m, d, ix, sc = self.model, self.data, self.ix, self.cfg.scene
        d.mocap_pos[ix.bed_mocap] = lay["bed_pos"]
        d.mocap_quat[ix.bed_mocap] = _yaw_quat(lay["bed_yaw"])
        rail = m.geom(f"{BED}_rail").id
        m.geom_pos[rail, 1] = lay["person_y"] + sc.rail_offset
        m.geom_pos[rail, 2] = lay["rail_height"] - sc.rail_panel / 2  # its top at the height
        d.mocap_pos[ix.person_mocap] = lay["segment_pos"]
        d.mocap_quat[ix.person_mocap] = np.stack([_yaw_quat(y) for y in lay["segment_yaw"]])
        d.qpos[ix.person_qpos.reshape(-1)] = 0.0
        d.qvel[ix.person_dof.reshape(-1)] = 0.0
        mujoco.mj_forward(m, d)

    def _targets(self, lay: dict) -> tuple[np.ndarray, np.ndarray]:
        """The hand's targets: positions (K + 1, 3) and rotations (K + 1, 3, 3), the approach
        first, then the wipe points.

        The approach holds the sponge over the first point, its face ``approach_clearance``
        higher than the rail's top (and at least ``approach_min`` off the skin), turned as at
        the first point.
        """
        c = self.cfg
        L = tool_length(c.scene) - c.press_depth
        wipe = lay["wipe_points"] + L * lay["wipe_normals"]
        p0, n0 = lay["wipe_points"][0], lay["wipe_normals"][0]
        rail_top = lay["mattress_z"] + lay["rail_height"]
        lift = max(c.approach_min, (rail_top + c.approach_clearance - p0[2]) / n0[2])
        approach = p0 + (tool_length(c.scene) + lift) * n0
        pos = np.concatenate([approach[None], wipe])
        normals = np.concatenate([n0[None], lay["wipe_normals"]])
        tangents = np.concatenate([lay["wipe_tangents"][:1], lay["wipe_tangents"]])
        rot = np.zeros((len(pos), 3, 3))
        for k, (t, normal) in enumerate(zip(tangents, normals, strict=True)):
            z = -normal
            x = t - (t @ z) * z
            x /= np.linalg.norm(x)
            rot[k] = np.stack([x, np.cross(z, x), z], axis=1)
        return pos, rot

    def _solve_wipe_chain(
        self, lay: dict, rng: np.random.Generator, accept: Callable | None = None
    ) -> np.ndarray | None:
        """IK solutions (K + 1, n) of the subgoals (approach, wipe points), or None.

        The first wipe point is solved from seeds around the start, with the sponge's long
        side either way along the path; its valid solutions are tried nearest to the start
        first. The approach is solved from it (the same arm posture, lifted). Each next wipe
        point is solved from the previous solution (and, if that touches the bed, from a few
        seeds around it): a valid solution within ``max_joint_step`` of the previous one
        continues the chain. ``accept(q_approach)`` filters the approach's solutions (before
        the chain is built). Sets ``lay["subgoal_pos"]``/``["subgoal_rot"]``.
        """
        pos, rot = self._targets(lay)
        n, c = self.robot.n_dof, self.cfg
        seeds = lay["q_start"] + rng.normal(0.0, 0.6, (c.ik_seeds, n))
        seeds[0] = lay["q_start"]
        flip = np.diag([-1.0, -1.0, 1.0])
        firsts = []
        for sign in (1, -1):
            qs, err = self._ik(seeds, pos[1], rot[1] if sign == 1 else rot[1] @ flip)
            for i in np.flatnonzero(err < 1e-3):
                if self.arm_contacts_ok(qs[i]):
                    firsts.append((float(np.linalg.norm(qs[i] - lay["q_start"])), sign, qs[i]))
        firsts.sort(key=lambda f: f[0])
        for _, sign, q1 in firsts[: c.chain_tries]:
            r = rot if sign == 1 else rot @ flip
            qa, err = self._ik(q1[None], pos[0], r[0])
            if err[0] > 1e-3 or not self.arm_contacts_ok(qa[0]):
                continue
            if accept is not None and not accept(qa[0]):
                continue
            chain = [qa[0], q1]
            for k in range(2, len(pos)):
                q = self._continue_chain(chain[-1], pos[k], r[k], rng)
                if q is None:
                    break
                chain.append(q)
            else:
                lay["subgoal_pos"], lay["subgoal_rot"] = pos, r
                return np.stack(chain)
        return None

    def _continue_chain(
        self, q_prev: np.ndarray, pos: np.ndarray, rot: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray | None:
        """A valid IK solution of (``pos``, ``rot``) near ``q_prev`` (n,), or None."""
        step = self.cfg.max_joint_step
        qs, err = self._ik(q_prev[None], pos, rot)
        if err[0] < 1e-3 and np.abs(qs[0] - q_prev).max() <= step and self.arm_contacts_ok(qs[0]):
            return qs[0]
        qs, err = self._ik(q_prev + rng.normal(0.0, 0.25, (6, len(q_prev))), pos, rot)
        for i in np.argsort(np.abs(qs - q_prev).max(1)):
            if np.abs(qs[i] - q_prev).max() > step:
                break
            if err[i] < 1e-3 and self.arm_contacts_ok(qs[i]):
                return qs[i]
        return None

    def _ik(self, seeds: np.ndarray, pos: np.ndarray, rot: np.ndarray):
        """:func:`solve_ik` of the hand on this scene within the robot's joint limits."""
        ix, r = self.ix, self.robot
        return solve_ik(self.model, self.data, ix.ee_body, ix.robot_qpos, ix.robot_dof, seeds,
                        pos, rot, r.q_min.numpy(), r.q_max.numpy())  # fmt: skip

    def arm_contacts_ok(self, q: np.ndarray) -> bool:
        """Whether the arm (with the tool) at ``q`` touches neither the bed, the rail nor the
        floor, and presses the person at most F_safe by the tissue spring (``k_tissue`` times
        the overlap; props at rest; leaves the arm at ``q``)."""
        self.set_arm(q)
        m, d, sc = self.model, self.data, self.cfg.scene
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            r1, r2 = self._robot_of_body[m.geom_bodyid[g1]], self._robot_of_body[m.geom_bodyid[g2]]
            if r1 == r2:
                continue
            prop = g2 if r1 else g1
            if not self._is_person[prop] or -c.dist * sc.k_tissue > self.cfg.f_safe:
                return False
        return True

    def _start_is_free(self, q: np.ndarray) -> bool:
        self.set_arm(q)
        d, m = self.data, self.model
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[int(c.geom1)], m.geom_bodyid[int(c.geom2)]
            if self._robot_of_body[b1] != self._robot_of_body[b2]:
                return False
        return True

    # ------------------------------------------------------------------ episode hooks
    def sample_initial_state(self, rng: np.random.Generator) -> dict:
        return self.sample_layout(rng)

    def apply_initial_state(self, state: dict) -> None:
        self._pose_props(state)
        self.wipe_points = state["wipe_points"].copy()
        self.wipe_normals = state["wipe_normals"].copy()
        # each point rides on its limb segment (body, and the mocap anchor it hangs from)
        self._wipe_bodies = np.asarray(self.ix.wiped_bodies)[state["wipe_segment"]]
        self._wipe_anchors = np.asarray(self.ix.wiped_anchors)[state["wipe_segment"]]
        self.subgoal_pos = state["subgoal_pos"].copy()
        self.subgoal_rot = state["subgoal_rot"].copy()
        self.subgoal_q = state["q_subgoals"].copy()
        self.covered[:] = False
        self._set_active(0)
        self.tool_force = self.person_force = 0.0

    @property
    def wipe_q(self) -> np.ndarray:
        """(K, n) the wipe points' IK solutions (the subgoals after the approach)."""
        return self.subgoal_q[1:]

    @property
    def wipe_goal_pos(self) -> np.ndarray:
        """(K, 3) the hand's targets at the wipe points."""
        return self.subgoal_pos[1:]

    @property
    def wipe_goal_rot(self) -> np.ndarray:
        """(K, 3, 3) the hand's target rotations at the wipe points."""
        return self.subgoal_rot[1:]

    def _set_active(self, g: int) -> None:
        self.active = int(g)
        self.goal_pos = self.subgoal_pos[g]
        self.goal_rot = self.subgoal_rot[g]
        self.goal_q = self.subgoal_q[g]

    def after_step(self) -> None:
        """Read the contacts on the person, update the coverage and the active subgoal: the
        approach until the hand is within ``approach_tol`` of it, then the first wipe point
        not yet covered (the last one when all are)."""
        self.read_person_contacts()
        c = self.cfg
        if self.tool_force > 0:
            d, ix = self.data, self.ix
            g = ix.sponge_geom
            R = d.geom_xmat[g].reshape(3, 3)
            face = d.geom_xpos[g] + 0.5 * c.scene.sponge_size[2] * R[:, 2]  # away from the hand
            # the points ride on their limb: the segments only translate on their slides
            moved = d.xpos[self._wipe_bodies] - d.mocap_pos[self._wipe_anchors]
            half = (0.5 * c.scene.sponge_size[0], 0.5 * c.scene.sponge_size[1])
            self.covered |= wipe_coverage(
                self.wipe_points + moved, face[None], R[None], half, c.cover_depth,
                np.array([self.tool_force]), (c.f_min, c.f_safe),
            )  # fmt: skip
        if self.active == 0:
            dp, dr = self.goal_error()
            if dp > c.approach_tol[0] or dr > c.approach_tol[1]:
                return
        left = np.flatnonzero(~self.covered)
        self._set_active(1 + (left[0] if len(left) else len(self.covered) - 1))

    def start_episode(self, rng: np.random.Generator) -> None:
        self.read_person_contacts()

    def read_person_contacts(self) -> None:
        """Sets ``tool_force`` (N, the sponge on the wiped limb) and ``person_force`` (N, the
        largest total over robot bodies, tool included, on the person) from the current
        contacts."""
        m, d = self.model, self.data
        per_body: dict[int, float] = {}
        tool_f = 0.0
        for i in range(d.ncon):
            con = d.contact[i]
            if con.exclude != 0 or con.efc_address < 0:
                continue
            g1, g2 = int(con.geom1), int(con.geom2)
            if self._is_person[g1] == self._is_person[g2]:
                continue
            person, other = (g1, g2) if self._is_person[g1] else (g2, g1)
            body = int(m.geom_bodyid[other])
            if not self._robot_of_body[body]:
                continue
            mujoco.mj_contactForce(m, d, i, self._force6)
            fn = abs(self._force6[0])
            per_body[body] = per_body.get(body, 0.0) + fn
            if other == self.ix.sponge_geom and self._is_wiped[person]:
                tool_f += fn
        self.tool_force = tool_f
        self.person_force = max(per_body.values(), default=0.0)

    # ------------------------------------------------------------------ goal and info hooks
    def goal_spec(self) -> dict:
        f32 = torch.float32
        return {
            keys.GOAL_POS: Unbounded(shape=(3,), dtype=f32),
            keys.GOAL_QUAT: Unbounded(shape=(4,), dtype=f32),
            keys.GOAL_Q: Unbounded(shape=(self.robot.n_dof,), dtype=f32),
            keys.GOAL_WIPE_POINTS: Unbounded(shape=(self._n_wipe, 3), dtype=f32),
            keys.GOAL_WIPE_DONE: Unbounded(shape=(self._n_wipe,), dtype=f32),
        }

    def goal_entries(self) -> dict:
        return {
            keys.GOAL_POS: self.goal_pos,
            keys.GOAL_QUAT: mat_to_quat(self.goal_rot),
            keys.GOAL_Q: self.goal_q,
            keys.GOAL_WIPE_POINTS: self.wipe_points,
            keys.GOAL_WIPE_DONE: self.covered.astype(np.float32),
        }

    def info_spec(self) -> dict:
        f32 = torch.float32
        return {
            keys.WIPE_COVERAGE: Unbounded(shape=(1,), dtype=f32),
            keys.TOOL_FORCE: Unbounded(shape=(1,), dtype=f32),
            keys.PERSON_FORCE: Unbounded(shape=(1,), dtype=f32),
            keys.PERSON_FORCE_VIOLATION: Categorical(2, shape=(1,), dtype=torch.bool),
        }

    def info_entries(self) -> dict:
        return {
            keys.WIPE_COVERAGE: [self.coverage],
            keys.TOOL_FORCE: [self.tool_force],
            keys.PERSON_FORCE: [self.person_force],
            keys.PERSON_FORCE_VIOLATION: [self.person_force > self.cfg.f_safe],
        }

    @property
    def coverage(self) -> float:
        """Fraction of the wipe points covered so far."""
        return float(self.covered.mean())

    def goal_error(self) -> tuple[float, float]:
        """(position error m, rotation error rad) of the hand to the active target."""
        p, R = self.ee_pose()
        return float(np.linalg.norm(p - self.goal_pos)), rotation_angle(R, self.goal_rot)

    def evaluate(self) -> tuple[bool, float]:
        return self.coverage >= self.cfg.success_coverage - 1e-9, self.goal_error()[0]

    def place_at_goal(self) -> None:
        """The person at rest, the arm at the last wipe point's IK solution."""
        d = self.data
        d.qpos[self.ix.person_qpos.reshape(-1)] = 0.0
        d.qvel[self.ix.person_dof.reshape(-1)] = 0.0
        self.set_arm(self.wipe_q[-1])

    # ------------------------------------------------------------------ diagnostics
    def straight_reach_contacts(self, k: int, n_points: int = 40) -> dict[str, bool]:
        """Which props the arm's links touch on the straight joint-space line from the start
        to wipe point ``k``'s IK solution (:meth:`line_contacts`)."""
        return self.line_contacts(self.layout["q_start"], self.wipe_q[k], n_points)

    def line_contacts(self, q0: np.ndarray, q1: np.ndarray, n_points: int = 40) -> dict:
        """What the arm touches on the straight joint-space line from ``q0`` to ``q1`` (n,)
        (props as they are, at rest; the simulator state is restored): ``{"person": bool,
        "bed": bool}`` for the arm's links (the tool excluded) and ``"tool_bed"``, whether
        the sponge tool touches the bed."""
        m, d = self.model, self.data
        saved = (d.qpos.copy(), d.qvel.copy())
        tool = {int(g) for g in np.flatnonzero(m.geom_bodyid == self.ix.tool_body)}
        bed = set(np.asarray(self.ix.bed_geoms).tolist())
        hit = {"person": False, "bed": False, "tool_bed": False}
        for s in np.linspace(0, 1, n_points):
            self.set_arm((1 - s) * q0 + s * q1)
            for c in d.contact[: d.ncon]:
                g1, g2 = int(c.geom1), int(c.geom2)
                r1 = self._robot_of_body[m.geom_bodyid[g1]]
                r2 = self._robot_of_body[m.geom_bodyid[g2]]
                if r1 == r2:
                    continue
                arm, prop = (g1, g2) if r1 else (g2, g1)
                if arm in tool:
                    hit["tool_bed"] |= prop in bed
                elif self._is_person[prop]:
                    hit["person"] = True
                elif prop in bed:
                    hit["bed"] = True
        d.qpos[:], d.qvel[:] = saved
        mujoco.mj_forward(m, d)
        return hit


def solve_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    body: int,
    qpos_adr: np.ndarray,
    dof_adr: np.ndarray,
    seeds: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    iters: int = 60,
    damping: float = 0.02,
    tol: float = 1e-5,
) -> tuple[np.ndarray, np.ndarray]:
    """Damped least-squares IK of body ``body``'s pose (``pos`` (3,) m, ``rot`` (3, 3)) on a
    MuJoCo model, from each of ``seeds`` (M, n) rad.

    Each iteration steps ``dq = J^T (J J^T + damping^2 I)^{-1} e`` with ``e`` the position
    error and the rotation error ``0.5 sum_i r_i x g_i`` (columns of the current and target
    rotations), clipped to ``[q_lo, q_hi]``, until ``|e| < tol`` or ``iters`` steps. Leaves
    the arm at the last seed's solution in ``data`` (other joints untouched).

    Returns:
        The solutions (M, n) and their errors (M,): position error (m) plus the Frobenius
        norm of the rotation difference.
    """
    n = len(qpos_adr)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    out, err = np.zeros((len(seeds), n)), np.zeros(len(seeds))
    lam = damping**2 * np.eye(6)
    for i, q0 in enumerate(np.asarray(seeds, dtype=np.float64)):
        q = q0.copy()
        for _ in range(iters):
            data.qpos[qpos_adr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            # 0.5 sum_i r_i x g_i = 0.5 vee(G R^T - R G^T)
            M = rot @ data.xmat[body].reshape(3, 3).T
            w = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
            e = np.concatenate([pos - data.xpos[body], w])
            if e @ e < tol * tol:
                break
            mujoco.mj_jacBody(model, data, jp, jr, body)
            J = np.concatenate([jp[:, dof_adr], jr[:, dof_adr]])  # (6, n)
            q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + lam, e), q_lo, q_hi)
        data.qpos[qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        R = data.xmat[body].reshape(3, 3)
        out[i] = q
        err[i] = np.linalg.norm(pos - data.xpos[body]) + np.linalg.norm(R - rot)
    return out, err


_BUILDER_ARGS = {"images", "scene"}


def bed_bathing_config(
    images: bool = True, image_size: int | tuple[int, int] = 64, **overrides
) -> BedBathingConfig:
    """The :class:`BedBathingConfig` with ``overrides`` (its field names).

    Raises:
        TypeError: for an unknown option, listing the known ones.
    """
    known = sorted({f.name for f in fields(BedBathingConfig)} - _BUILDER_ARGS)
    bad = sorted(set(overrides) - set(known))
    if bad:
        raise TypeError(f"unknown Bed Bathing option(s) {bad}; BedBathingConfig fields: {known}")
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    cfg = BedBathingConfig(scene=BedSceneConfig(camera=CameraConfig(height=h, width=w)),
                           images=images)  # fmt: skip
    for name, value in overrides.items():
        setattr(cfg, name, value)
    return cfg


@ENVS.register("bed-bathing", description="wipe a person's arm in bed, reaching over the rail")
def make_bed_bathing(
    seed: int = 0,
    images: bool = True,
    image_size: int | tuple[int, int] = 64,
    device: str | torch.device = "cpu",
    **overrides,
) -> BedBathingEnv:
    """Build a :class:`BedBathingEnv`; ``overrides`` set :class:`BedBathingConfig` fields.

    Raises:
        TypeError: for a keyword that is neither an argument nor a ``BedBathingConfig`` field.
    """
    return BedBathingEnv(bed_bathing_config(images, image_size, **overrides), seed=seed,
                         device=device)  # fmt: skip


__all__ = [
    "PERSON",
    "BedBathingConfig",
    "BedBathingEnv",
    "BedBathingIndex",
    "BedSceneConfig",
    "Segment",
    "bed_bathing_config",
    "make_bed_bathing",
    "right_arm",
    "solve_ik",
    "wipe_path",
]
