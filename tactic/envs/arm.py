"""An arm with a tactile skin as a torchrl environment: the base every task fills in.

:class:`ArmEnv` owns everything the tasks share: the MuJoCo scene of the arm
(:mod:`tactic.envs.scene`), the 1 kHz joint impedance loop under 40 Hz joint-velocity
commands (:mod:`tactic.envs.control`), the skin (:mod:`tactic.envs.skin`), the overhead
RGB-D camera with segmentation and the proximity mask (:mod:`tactic.envs.camera`,
:mod:`tactic.envs.proximity`), the torchrl specs, ``_step``/``_reset``, the observation, the
goal observation and the :class:`~tactic.envs.task.TaskSpec` (``env.task``). Specs are sized
from the robot (``robot.n_dof`` joints, ``robot.n_taxels`` pads).

A task is a subclass that fills in hooks (as torchrl's MuJoCo tasks do on their base env):

==========================  ===========================================================
hook                        what the task supplies
==========================  ===========================================================
``add_props(spec)``         its bodies, attached to the arm's ``MjSpec`` before compiling
``object_geoms(model)``     geom ids segmented as ``keys.OBJECT`` (default: none)
``index_scene(model)``      the scene's ids; extend :class:`~tactic.envs.scene.ArmIndex`
``sample_initial_state``    ``(rng) -> dict`` with at least ``"q_start"`` (n,) rad: the
                            episode's layout, start and goal (kept as ``env.layout``)
``apply_initial_state``     place the props and set the goal (before the arm is placed)
``start_episode(rng)``      anything drawn after the arm is placed (default: nothing)
``update_props(t)``         move props before each physics step at time t s (default: none)
``after_step()``            bookkeeping on the new state after a step's physics, before the
                            observation (default: none; Bed Bathing's wipe coverage)
``tool_contacts(model)``    ``(tool bodies, geoms)``: a tool the arm carries, part of the
                            arm, whose contacts with those geoms are the task's signal, not
                            skin readings (default: none)
``info_spec()``             ``{key: spec}`` of task entries under ``keys.INFO`` (default none)
``info_entries()``          ``{key: array}``, their current values, same keys
``goal_spec()``             ``{key: spec}`` of the goal entries (keys under ``keys.GOAL``)
``goal_entries()``          ``{key: array}``, the current goal, same keys
``evaluate()``              ``(success, goal distance m)`` of the current state
``reward(td)``              the step's reward (default: minus the goal distance)
``place_at_goal()``         put the scene in its goal state (for :meth:`goal_observation`)
``goal_marker()``           where pictures draw the goal (default: ``keys.GOAL_POS``)
``planning_scene()``        the props as the data collection's RRT checks them
                            (default: where they stand, all rigid)
``view_camera``             class attribute: the third-person camera of pictures and
                            videos (``ViewConfig`` fields; default: framed for the Maze)
==========================  ===========================================================

Adding a task is a new module + one registration: subclass :class:`ArmEnv` (and
:class:`ArmConfig` for its options), write the hooks, and register a builder::

    from tactic.envs import ENVS, ArmConfig, ArmEnv

    @ENVS.register("reach-box", description="touch the top of a box")
    def make_reach_box(seed: int = 0, images: bool = False) -> ReachBoxEnv:
        return ReachBoxEnv(ArmConfig(images=images), seed=seed)

``tactic.envs.make("reach-box", seed=0)`` then builds it (unknown keywords are errors);
``tests/envs/test_task_registration.py`` registers such a toy task from outside the package.
:mod:`tactic.envs.maze` is the full example.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase

from tactic import keys
from tactic.envs.camera import Camera
from tactic.envs.control import ImpedanceConfig, JointImpedance
from tactic.envs.proximity import ProximityConfig, proximity_mask, radius_for_resolution
from tactic.envs.scene import ArmIndex, SceneConfig, build_arm_spec, index_arm
from tactic.envs.skin import Skin, SkinConfig
from tactic.envs.task import TaskSpec
from tactic.geometry import mat_to_quat
from tactic.registry import Registry
from tactic.robots import DEFAULT_ROBOT, Robot, load_robot

ENVS: Registry[EnvBase] = Registry("task")  # task name -> environment builder


@dataclass
class PlanningScene:
    """The props as the data collection's collision checks see them (:mod:`tactic.data.rrt`).

    Attributes:
        mocap_pos: (nmocap, 3) m, and ``mocap_quat`` (nmocap, 4): where the mocap props stand.
        compliant_geoms: geom ids of props hinged at the floor with a torsional spring, which
            the planner's ``"contact"`` mode may push into within a force bound; contact
            with any other prop is a collision.
        hinge_stiffness: N m / rad, the spring of those props (force ``kappa delta / h^2``).
        spring_geoms: geom ids of props on a linear spring (Bed Bathing's person), pressable
            in ``"contact"`` mode too.
        spring_stiffness: N/m, their spring (force ``k delta``).
    """

    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    compliant_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    hinge_stiffness: float = 0.0
    spring_geoms: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    spring_stiffness: float = 0.0


@dataclass
class ArmConfig:
    """What every arm task has: scene, skin, control, mask, rates and force limits.

    F_safe, f_min and the control period reach the controllers and the metrics through
    ``env.task`` (:class:`~tactic.envs.task.TaskSpec`).
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    skin: SkinConfig = field(default_factory=SkinConfig)
    control: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    proximity: ProximityConfig = field(default_factory=ProximityConfig)
    robot: str = DEFAULT_ROBOT  # registered robot (tactic.robots.ROBOTS)
    # taxel layout of the robot's skin (tactic.robots.SKIN_LAYOUTS); None: the robot's default
    skin_layout: str | None = None
    images: bool = True  # render RGB-D, segmentation and the proximity mask each step
    control_dt: float = 0.025  # s, dt: 40 Hz commands
    max_steps: int = 1200  # 30 s episodes
    f_safe: float = 15.0  # N, F_safe: per-taxel safe force
    f_min: float = 2.0  # N, f_min: active-contact threshold (mask disks, shaping)
    # planner settings tuned for the task on non-evaluation seeds, ((section.field, value),
    # ...) as ``tactic eval --set`` takes them; they reach every controller via TaskSpec.planner
    planner: tuple = ()


class PoseGoalMixin:
    """Goal entries of a task whose goal is an end-effector pose reached at a joint
    configuration: ``goal_pos`` (3,) m, ``goal_rot`` (3, 3) and ``goal_q`` (n,) rad, set by
    the task at reset (the Maze, Reach)."""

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


class ArmEnv(EnvBase):
    """An arm with a skin in a MuJoCo scene, producing the keys of :mod:`tactic.keys`.

    Subclasses are tasks: see the module docstring for the hooks.

    Args:
        cfg: the task configuration (an :class:`ArmConfig` or a subclass of it).
        seed: seed of the episode stream (layouts, starts, goals, sensor noise);
            ``set_seed`` re-seeds it.
        robot: a loaded robot (``load_robot(cfg.robot)`` when None).
        device: torch device of the produced tensors.

    Attributes:
        model, data: the compiled MuJoCo model and its state.
        ix: ids into the model (:class:`~tactic.envs.scene.ArmIndex` or a task's extension).
        controller: the joint impedance law; skin: the tactile skin; camera: the overhead
            camera (None without images).
        layout: the current episode's initial state, as drawn by ``sample_initial_state``.
        qd_max: (n,) joint speed limits, rad/s (commands are clipped to them).
        timings: ms of the last observation's render and mask.
    """

    task_name: str = "arm"  # TaskSpec.name; a registered task's name
    # the third-person camera pictures and videos of the task use (ViewConfig fields: lookat,
    # distance, azimuth, elevation); empty: ViewConfig's defaults, framed for the Maze
    view_camera: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        cfg: ArmConfig,
        seed: int = 0,
        robot: Robot | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.cfg = cfg
        self.robot = robot or load_robot(cfg.robot, skin=cfg.skin_layout)
        if cfg.skin_layout is not None and self.robot.layout.name != cfg.skin_layout:
            raise ValueError(
                f"the robot carries skin {self.robot.layout.name!r} but the config asks for "
                f"{cfg.skin_layout!r}; pass skin_layout={self.robot.layout.name!r} or load the "
                f"robot with skin={cfg.skin_layout!r}"
            )
        spec = build_arm_spec(self.robot, cfg.scene)
        self.add_props(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.ix = ix = self.index_scene(self.model)
        self.n_sub = round(cfg.control_dt / self.model.opt.timestep)
        if abs(self.n_sub * self.model.opt.timestep - cfg.control_dt) > 1e-9:
            raise ValueError("control_dt must be a multiple of the physics timestep")
        torque_limit = self.model.actuator_ctrlrange[ix.actuators, 1]
        self.controller = JointImpedance.for_robot(cfg.control, self.robot, torque_limit)
        tools = self.tool_contacts(self.model)
        self.skin = Skin(self.model, self.robot, ix.robot_bodies, cfg.skin, tool_contacts=tools)
        self.qd_max = self.robot.qd_max.numpy().copy()
        self.camera = None
        if cfg.images:
            if (ix.taxel_sites < 0).any():
                raise ValueError("images need the taxel sites: set cfg.scene.taxel_sites=True")
            c = cfg.scene.camera
            self.camera = Camera(self.model, ix.camera, c.height, c.width, ix.geom_class)
        self._radius = cfg.proximity.radius_px or radius_for_resolution(cfg.scene.camera.height)
        self._rng = np.random.default_rng(seed)
        self._steps = 0
        self._time = 0.0  # s, simulated time since the episode start
        self.timings: dict[str, float] = {}
        self.layout: dict[str, Any] = {}
        self._make_specs()

    # ------------------------------------------------------------------ task hooks
    def add_props(self, spec: mujoco.MjSpec) -> None:
        """Attach the task's bodies to the arm's scene (before it is compiled)."""

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        """Geom ids of the objects the arm may touch (segmented as ``keys.OBJECT``)."""
        return np.zeros(0, dtype=np.int64)

    def index_scene(self, model: mujoco.MjModel) -> ArmIndex:
        """Ids into the compiled scene; a task with props returns an extended index."""
        return index_arm(model, self.robot, self.object_geoms(model))

    def sample_initial_state(self, rng: np.random.Generator) -> dict[str, Any]:
        """The episode's initial state; at least ``"q_start"`` (n,) rad.

        The default starts at the robot's home configuration with no goal.
        """
        return {"q_start": np.asarray(self.robot.q_home, dtype=np.float64)}

    def apply_initial_state(self, state: dict[str, Any]) -> None:
        """Place the props and set the goal of ``state`` (after ``mj_resetData``)."""

    def start_episode(self, rng: np.random.Generator) -> None:
        """Draw and apply whatever depends on the placed arm (called after the skin reset)."""

    def update_props(self, t: float) -> None:
        """Move props before the physics step at episode time ``t`` s (dynamic scenes)."""

    def after_step(self) -> None:
        """Task bookkeeping on the state a step's physics produced, before it is observed."""

    def tool_contacts(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray] | None:
        """``(tool body ids, geom ids)``: the contacts of a tool on the arm with those geoms
        are the task's, which the skin does not read (default: None, no tool)."""
        return None

    def info_spec(self) -> dict[tuple[str, str], TensorSpec]:
        """Specs of the task's own per-step entries, keyed by full keys under ``keys.INFO``."""
        return {}

    def info_entries(self) -> dict[tuple[str, str], Any]:
        """The task's per-step entries (same keys as :meth:`info_spec`), array-likes."""
        return {}

    def goal_spec(self) -> dict[tuple[str, str], TensorSpec]:
        """Specs of the goal entries, keyed by full keys under ``keys.GOAL``."""
        return {}

    def goal_entries(self) -> dict[tuple[str, str], np.ndarray]:
        """The current goal's entries (same keys as :meth:`goal_spec`)."""
        return {}

    def evaluate(self) -> tuple[bool, float]:
        """``(success, goal distance in m)`` of the current state."""
        return False, 0.0

    def reward(self, td: TensorDictBase) -> torch.Tensor:
        """The step's reward (1,) from its observation ``td``: minus the goal distance."""
        return -td.get(keys.GOAL_DIST).clone()

    def place_at_goal(self) -> None:
        """Put the scene in its goal state: props at rest, the arm at a goal configuration."""
        raise NotImplementedError(f"task {self.task_name!r} has no goal configuration")

    def goal_marker(self) -> tuple[np.ndarray, float] | None:
        """Where pictures draw the goal: position (3,) m and radius m (the success radius).

        The default is the goal's end-effector position with ``cfg.success_pos`` (0.03 m if
        the config has none); None for a task without ``keys.GOAL_POS``.
        """
        goal = self.goal_entries()
        if keys.GOAL_POS not in goal:
            return None
        pos = np.asarray(goal[keys.GOAL_POS], dtype=np.float64)
        return pos, float(getattr(self.cfg, "success_pos", 0.03))

    def planning_scene(self) -> PlanningScene:
        """The props for the data collection's collision checks: as they stand now, rigid."""
        return PlanningScene(self.data.mocap_pos.copy(), self.data.mocap_quat.copy())

    # ------------------------------------------------------------------ the task record
    @property
    def task(self) -> TaskSpec:
        """Limits, rates and goal keys of this task, for controllers and metrics."""
        cfg = self.cfg
        return TaskSpec(
            name=self.task_name,
            robot=self.robot.name,
            n_dof=self.robot.n_dof,
            n_taxels=self.robot.n_taxels,
            skin=self.robot.layout.name,
            control_dt=cfg.control_dt,
            f_safe=cfg.f_safe,
            f_min=cfg.f_min,
            max_steps=cfg.max_steps,
            goal_keys=tuple(self.goal_spec()),
            checkpoints=getattr(cfg, "checkpoints", None),
            planner=tuple(cfg.planner),
        )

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
        parts = {keys.OBS: Composite(obs)}
        goal = _under_goal(self.goal_spec())
        if goal:
            parts[keys.GOAL] = Composite(goal)
        parts[keys.INFO] = Composite(
            {
                keys.SUCCESS[1]: flag.clone(),
                keys.FORCE_VIOLATION[1]: flag.clone(),
                keys.ACTION_CLIPPED[1]: flag.clone(),
                keys.GOAL_DIST[1]: Unbounded(shape=(1,), dtype=f32),
                keys.UNSENSED_FORCE[1]: Unbounded(shape=(1,), dtype=f32),
                **_under(keys.INFO, self.info_spec()),
            }
        )
        self._info_dtypes = {k: s.dtype for k, s in self.info_spec().items()}
        self.observation_spec = Composite(parts)
        qd = torch.as_tensor(self.qd_max, dtype=f32)
        self.action_spec = Bounded(-qd, qd, shape=(n,), dtype=f32)
        self.reward_spec = Unbounded(shape=(1,), dtype=f32)
        self.done_spec = Composite(
            {k: flag.clone() for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)}
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ state helpers
    def set_arm(self, q: np.ndarray) -> None:
        """Put the arm at ``q`` (n,) rad at rest (all velocities zero) and update kinematics."""
        self.data.qpos[self.ix.robot_qpos] = q
        self.data.qvel[:] = 0
        mujoco.mj_forward(self.model, self.data)

    def begin_episode(self, q: np.ndarray, rng: np.random.Generator) -> None:
        """Restart the controller at ``q`` (n,), the skin (offsets from ``rng``) and the clock.

        ``reset`` calls it; code that poses the scene itself (calibration pushes) too.
        """
        self.controller.reset(q)
        self.skin.reset(rng)
        self._steps = 0
        self._time = 0.0

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current end-effector position (3,) m and rotation (3, 3) from the simulator."""
        b = self.ix.ee_body
        return self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()

    # ------------------------------------------------------------------ torchrl
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self.sample_initial_state(self._rng)
        self.layout = state
        mujoco.mj_resetData(self.model, self.data)
        self.apply_initial_state(state)
        self.set_arm(state["q_start"])
        self.begin_episode(state["q_start"], self._rng)
        self.start_episode(self._rng)
        td = self._observe(clipped=False)
        td.update(self._done_flags(False, False))
        return td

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
            d.ctrl[ix.actuators] = tau
            self.update_props(self._time)
            mujoco.mj_step(m, d)
            self._time += dt
        self._steps += 1
        self.after_step()
        td = self._observe(clipped=clipped)
        success = bool(td.get(keys.SUCCESS).item())
        truncated = self._steps >= self.cfg.max_steps and not success
        td.update(self._done_flags(success, truncated))
        td.set(keys.REWARD, self.reward(td))
        return td

    def _done_flags(self, terminated: bool, truncated: bool) -> dict:
        t = lambda b: torch.tensor([b], dtype=torch.bool, device=self.device)  # noqa: E731
        return {
            keys.DONE: t(terminated or truncated),
            keys.TERMINATED: t(terminated),
            keys.TRUNCATED: t(truncated),
        }

    # ------------------------------------------------------------------ observation
    def _observe(self, clipped: bool) -> TensorDictBase:
        m, d, ix = self.model, self.data, self.ix
        forces = self.skin.read(m, d, self._rng)
        p, R = self.ee_pose()
        success, dist = self.evaluate()
        f32 = torch.float32
        t = lambda x, dt=f32: torch.as_tensor(np.asarray(x), dtype=dt, device=self.device)  # noqa: E731
        obs = {
            keys.TACTILE[1]: t(forces),
            keys.Q[1]: t(d.qpos[ix.robot_qpos]),
            keys.QD[1]: t(d.qvel[ix.robot_dof]),
            keys.EE_POS[1]: t(p),
            keys.EE_QUAT[1]: t(mat_to_quat(R)),
        }
        if self.camera is not None:
            obs.update(self._observe_images(forces, t))
        b = lambda x: torch.tensor([bool(x)], device=self.device)  # noqa: E731
        parts: dict[str, Any] = {keys.OBS: obs}
        goal = _under_goal(self.goal_entries())
        if goal:
            parts[keys.GOAL] = {k: t(v) for k, v in goal.items()}
        parts[keys.INFO] = {
            keys.SUCCESS[1]: b(success),
            keys.FORCE_VIOLATION[1]: b(forces.max() > self.cfg.f_safe),
            keys.ACTION_CLIPPED[1]: b(clipped),
            keys.GOAL_DIST[1]: t([dist]),
            keys.UNSENSED_FORCE[1]: t([self.skin.unsensed]),
        }
        for k, v in self.info_entries().items():
            parts[keys.INFO][k[1]] = t(v, self._info_dtypes[k])
        return TensorDict(parts, batch_size=[], device=self.device)

    def _observe_images(self, forces: np.ndarray, t) -> dict[str, torch.Tensor]:
        """RGB, depth, segmentation and the proximity mask M_t of the current state."""
        img = self.render_images(forces)
        return {
            keys.RGB[1]: t(img["rgb"], torch.uint8),
            keys.DEPTH[1]: t(img["depth"]),
            keys.SEGMENTATION[1]: t(img["segmentation"], torch.int64),
            keys.PROXIMITY[1]: t(img["proximity"]),
        }

    def render_images(self, forces: np.ndarray, camera: Camera | None = None) -> dict:
        """The observation images of the current state as NumPy arrays: ``rgb`` (h, w, 3)
        uint8, ``depth`` (h, w) m, ``segmentation`` (h, w) and ``proximity`` (h, w) in [0, 1],
        the mask M_t of the pad ``forces`` (n_taxels,) N.

        ``camera`` defaults to the environment's; a blind environment (``images=False``) can
        still draw its observation pictures through a :class:`~tactic.envs.camera.Camera` of
        its overhead camera (videos of controllers that plan without images).
        """
        cam = camera or self.camera
        if cam is None:
            raise ValueError("this environment renders no images; pass a camera")
        d = self.data
        t0 = time.perf_counter()
        img = cam.render(d)
        t1 = time.perf_counter()
        T = cam.extrinsic(d)
        taxels_cam = (d.site_xpos[self.ix.taxel_sites] - T[:3, 3]) @ T[:3, :3]
        radius = self._radius
        if camera is not None:
            radius = self.cfg.proximity.radius_px or radius_for_resolution(cam.height)
        img["proximity"] = proximity_mask(
            img["depth"],
            img["segmentation"],
            cam.K,
            taxels_cam,
            forces,
            d_max=self.cfg.proximity.d_max,
            f_min=self.cfg.f_min,
            radius_px=radius,
        )
        if camera is None:
            self.timings = {
                "render_ms": (t1 - t0) * 1e3,
                "mask_ms": (time.perf_counter() - t1) * 1e3,
            }
        return img

    def goal_observation(self) -> TensorDictBase:
        """The observation the robot would have at the goal (for the latent goal cost).

        Returns a TensorDict holding the ``keys.OBS`` entries (same keys as a step's).

        Formed like any observation: the task places the scene in its goal state
        (:meth:`place_at_goal`: props at rest, the arm at a goal configuration, velocities
        zero), the scene is rendered and the skin read (resting contacts included), then
        the simulator state is restored exactly.
        """
        m, d = self.model, self.data
        saved = copy.copy(d)  # MjData supports copy: a full snapshot of the state
        self.place_at_goal()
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

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self.camera is not None:
            self.camera.close()
            self.camera = None
        super().close(raise_if_closed=raise_if_closed)


def _under_goal(entries: dict) -> dict:
    """``{(GOAL, name): x}`` -> ``{name: x}``; every key must sit directly under ``keys.GOAL``."""
    return _under(keys.GOAL, entries)


def _under(root: str, entries: dict) -> dict:
    """``{(root, name): x}`` -> ``{name: x}``; every key must sit directly under ``root``."""
    out = {}
    for k, v in entries.items():
        if not (isinstance(k, tuple) and len(k) == 2 and k[0] == root):
            raise ValueError(f"{root} keys must be ({root!r}, name), got {k!r}")
        out[k[1]] = v
    return out


__all__ = ["ENVS", "ArmConfig", "ArmEnv", "PlanningScene"]
