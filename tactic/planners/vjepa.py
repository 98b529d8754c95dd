"""Planning with a V-JEPA 2-AC-style world model: the rollout model and the controllers.

:class:`VJEPARollout` makes a trained :class:`~tactic.models.vjepa_ac.VJEPA2AC` a
:class:`~tactic.planners.interfaces.LatentRolloutModel`. One rollout step is one of the
model's frames (``frame_stride`` control periods, ``frame_dt`` s): candidate actions
(N, H, n) are joint velocities held over a frame. The rollout integrates them into the
joint trajectory q_hat (F_k, :func:`~tactic.planners.hybrid_goal.integrate_joints`), which
the predictor reads as its future state tokens and the hybrid cost reads through forward
kinematics, and predicts the frames' latents autoregressively. The latent context is the
last ``c`` frames, ``frame_stride`` rows apart, ending at the newest observation; each
observation's image is encoded only when a context first needs it.

The goal latent is the encoding of the task's goal observation
(:meth:`~tactic.envs.arm.ArmEnv.goal_observation`): the scene rendered with the arm at the
goal configuration, as V-JEPA 2-AC plans toward an image of the goal.

Registered controllers (``make_controller(name, task=env.task, world_model=...)``):

=====================  ===================================================================
vjepa-cem              V-JEPA 2-AC's planner: CEM on the L1 latent goal energy
vjepa-cem-hybrid       the same + the FK end-effector goal term (w_ee ||p_ee - p_goal||)
vjepa-mppi             MPPI (no contact shaping, no QP) on the latent goal energy
vjepa-mppi-hybrid      MPPI on the hybrid goal cost
=====================  ===================================================================

Options: ``task``; ``world_model`` (a ``tactic fit`` checkpoint of
:class:`~tactic.models.vjepa_ac.VJEPA2AC`; default: the role ``vjepa_ac`` in the task's
checkpoint folder, ``checkpoints/<task.checkpoints>/vjepa_ac_cpu.ckpt``); ``goal``
(:class:`~tactic.planners.hybrid_goal.HybridGoalConfig`, ``w_ee`` is set to 0 by the
latent-only variants); ``cem`` (:class:`~tactic.planners.cem.CEMConfig`) or ``mppi``
(:class:`~tactic.planners.mppi.MPPIConfig`, default without the cross-replan smoothing term:
the goal energies are of order 1 and the Maze's ``w_smooth`` would dominate them);
``robot``, ``device``. The first action of a plan is held for one frame before replanning
(CEM: ``n_execute`` defaults to the stride).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict, TensorDictBase

from tactic import keys
from tactic.checkpoints import resolve_checkpoint
from tactic.planners.cem import CEM, CEMConfig
from tactic.planners.controller import CONTROLLERS, PlannerModule, _setup, _variant
from tactic.planners.hybrid import R_LATENT, R_Z_GOAL
from tactic.planners.hybrid_goal import HybridGoalConfig, HybridGoalCost, integrate_joints
from tactic.planners.interfaces import Planner
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import R_DQ, R_EE_POS, R_Q, R_QD
from tactic.robots import Robot

if TYPE_CHECKING:
    from tactic.envs.task import TaskSpec
    from tactic.models.vjepa_ac import VJEPA2AC


class VJEPARollout:
    """A :class:`~tactic.models.vjepa_ac.VJEPA2AC` as a latent rollout model.

    Args:
        robot: kinematics of the planner (dtype/device of the rollout TensorDict).
        model: the trained predictor (with its frozen encoder).
        control_dt: s, the environment's control period (a frame is ``frame_stride`` of them).
        context_frames: c, frames of context (default: the model's).

    Attributes:
        frame_dt: s, one rollout step. timings: ms of the last encode / rollout.
    """

    def __init__(
        self, robot: Robot, model: VJEPA2AC, control_dt: float, context_frames: int | None = None
    ) -> None:
        self.robot, self.model = robot, model.eval()
        self.stride = model.frame_stride
        self.frame_dt = control_dt * self.stride
        self.c = int(context_frames or model.context_frames)
        self.reset()

    # ------------------------------------------------------------------ context
    def reset(self) -> None:
        """Forget the observations, the executed actions and the goal latent."""
        self._rgb: list[torch.Tensor] = []  # (H, W, 3) uint8 per kept row
        self._q: list[torch.Tensor] = []  # (n,) rad per kept row
        self._z: list[torch.Tensor | None] = []  # (P, d) once encoded
        self._a: list[torch.Tensor] = []  # (n,) rad/s executed after each kept row but the last
        self.z_goal: torch.Tensor | None = None
        self.timings: dict[str, float] = {}

    @property
    def _keep(self) -> int:
        return (self.c - 1) * self.stride + 1  # rows a context spans

    def observe(self, obs: TensorDictBase, last_action: torch.Tensor | None = None) -> None:
        """Keep the newest observation's image and joints, and the action that led to it."""
        if keys.RGB not in obs.keys(True):
            raise KeyError("the V-JEPA planner needs RGB observations (make the task with images)")
        if self._rgb and last_action is not None:
            self._a.append(last_action.detach().to(self.robot.q_min))
        elif self._rgb:  # an observation without the action before it: the arm held still
            self._a.append(self.robot.q_min.new_zeros(self.robot.n_dof))
        self._rgb.append(obs.get(keys.RGB))
        self._q.append(obs.get(keys.Q).to(self.robot.q_min))
        self._z.append(None)
        k = self._keep
        self._rgb, self._q, self._z = self._rgb[-k:], self._q[-k:], self._z[-k:]
        self._a = self._a[-(k - 1) :] if k > 1 else []

    @torch.no_grad()
    def set_goal(self, goal_obs: TensorDictBase) -> None:
        """z_g: the encoding (P, d) of the goal observation's RGB image."""
        if keys.RGB not in goal_obs.keys(True):
            raise KeyError("the goal observation has no RGB image (make the task with images)")
        self.z_goal = self.model.encode_frames(goal_obs.get(keys.RGB)).to(self.robot.q_min)

    def _latent(self, i: int) -> torch.Tensor:
        if self._z[i] is None:
            t0 = time.perf_counter()
            self._z[i] = self.model.encode_frames(self._rgb[i]).to(self.robot.q_min)
            self.timings["encode_ms"] = (time.perf_counter() - t0) * 1e3
        return self._z[i]

    def latest_latent(self) -> torch.Tensor:
        """(P d,) the newest observation's latent, flattened."""
        if not self._rgb:
            raise RuntimeError("call observe(obs) before asking for the latest latent")
        return self._latent(len(self._rgb) - 1).flatten()

    def context(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(z (1, c, P, d), q (1, c, n), a (1, c - 1, n))``: the context frames, ``stride``
        rows apart and ending at the newest observation (the first one repeated, with zero
        actions, before enough rows exist), and the mean executed action between them."""
        if not self._rgb:
            raise RuntimeError("call observe(obs) before planning")
        last = len(self._rgb) - 1
        rows = [max(0, last - k * self.stride) for k in reversed(range(self.c))]
        z = torch.stack([self._latent(i) for i in rows])
        q = torch.stack([self._q[i] for i in rows])
        acts = []
        for i, j in zip(rows[:-1], rows[1:], strict=True):
            zero = self.robot.q_min.new_zeros(self.robot.n_dof)
            acts.append(torch.stack(self._a[i:j]).mean(0) if j > i else zero)
        a = torch.stack(acts) if acts else q.new_zeros(0, self.robot.n_dof)
        return z[None], q[None], a[None]

    # ------------------------------------------------------------------ rollout
    @torch.no_grad()
    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """Rollout TensorDict (N, H) of frame actions (N, H, n) rad/s: ``q``, ``qd``, ``dq``,
        ``ee_pos`` (kinematic) and ``latent`` (N, H, P, d), ``z_goal`` when a goal is set."""
        z, q_ctx, a_ctx = self.context()
        u = actions.to(self.robot.q_min)
        N, H = u.shape[:2]
        q0 = state.get(keys.Q).to(u)
        q_hat = integrate_joints(q0, u, self.frame_dt)  # (N, H, n)
        t0 = time.perf_counter()
        z_hat = self.model.rollout(z, q_ctx, a_ctx, u, q_hat).to(u)
        self.timings["latent_ms"] = (time.perf_counter() - t0) * 1e3
        ee = self.robot.ee_pose(q_hat)[0]
        td = TensorDict(
            {R_Q: q_hat, R_QD: u, R_DQ: self.frame_dt * u, R_EE_POS: ee, R_LATENT: z_hat},
            batch_size=[N, H],
        )
        if self.z_goal is not None:
            td.set(R_Z_GOAL, self.z_goal.expand(N, H, *self.z_goal.shape))
        return td

    def rescore(self, state, actions, rollout, costs, total_cost) -> torch.Tensor:
        """One fidelity: the costs as they are."""
        return costs


class HeldPlanner:
    """Execute a planner's first action for ``hold`` control steps (one model frame).

    Wraps a :class:`~tactic.planners.interfaces.Planner` whose step covers a frame of several
    control periods; the inner planner shifts its warm start by one of its own steps.
    """

    def __init__(self, planner: Planner, hold: int) -> None:
        self.planner, self.hold = planner, int(hold)
        self.robot, self.model = planner.robot, planner.model

    @property
    def stats(self) -> dict:
        return getattr(self.planner, "stats", {})

    def reset(self) -> None:
        self.planner.reset()

    def step(self, state: TensorDictBase) -> torch.Tensor:
        a = self.planner.step(state)  # (m, n)
        return a[:1].expand(self.hold, -1).clone()


# ------------------------------------------------------------------ controllers
def _build(
    *,
    planner: str,
    hybrid: bool,
    task: TaskSpec | None = None,
    world_model: str | Path | None = None,
    goal: HybridGoalConfig | None = None,
    cem: CEMConfig | None = None,
    mppi: MPPIConfig | None = None,
    robot: Robot | None = None,
    device: str | torch.device = "cpu",
    model_cls: type | None = None,
    role: str = "vjepa_ac",
) -> PlannerModule:
    """A V-JEPA 2-AC planner on the task's robot from a ``vjepa_ac`` checkpoint; with
    ``model_cls`` (a :class:`~tactic.models.vjepa_ac.VJEPA2AC` subclass, e.g.
    :class:`~tactic.models.dino_wm.DinoWM`) and its checkpoint ``role``, the same planners on
    that model (:mod:`tactic.planners.dino`)."""
    from tactic.models.vjepa_ac import VJEPA2AC

    model_cls = model_cls or VJEPA2AC
    if mppi is None:  # the goal energies are O(1): the Maze's smoothing weight would dominate
        mppi = MPPIConfig(w_smooth=0.0)
    goal_keys, robot, mcfg, _ = _setup(task, robot, mppi, None, False, False, torch.float32,
                                       device)  # fmt: skip
    control_dt = task.control_dt if task is not None else mcfg.dt
    group = task.checkpoints if task is not None else None
    path = resolve_checkpoint(world_model, role, group=group)
    model = model_cls.load(path, map_location=device)
    if model.n_dof != robot.n_dof:
        raise ValueError(
            f"{model_cls.__name__} predictor {path} was trained for {model.n_dof} joints; robot "
            f"{robot.name!r} has {robot.n_dof}: train one on this task's data (configs/)"
        )
    gcfg = dataclasses.replace(goal or HybridGoalConfig())
    if not hybrid:
        gcfg.w_ee = 0.0
    elif gcfg.goal_key not in goal_keys:
        raise ValueError(
            f"the hybrid goal cost reads {gcfg.goal_key} (the goal end-effector position); task "
            f"{task.name if task else 'maze'!r} provides {list(goal_keys)}"
        )
    rollout = VJEPARollout(robot, model, control_dt)
    cost = HybridGoalCost(robot, gcfg, dt=rollout.frame_dt)
    if planner == "cem":
        ccfg = cem or CEMConfig(n_execute=model.frame_stride)
        plan: Planner = CEM(robot, rollout, cost, ccfg)
    else:
        mcfg.dt = rollout.frame_dt  # one MPPI step = one frame
        mcfg.n_execute = 1
        inner = MPPI(robot, rollout, cost.step_cost, mcfg, terminal=cost.mppi_terminal())
        plan = HeldPlanner(inner, model.frame_stride)
    in_keys = [keys.Q, keys.QD, keys.RGB, *goal_keys]
    return PlannerModule(plan, in_keys, goal_keys=goal_keys)


def _register(name: str, description: str, planner: str, hybrid: bool) -> None:
    drop = ["mppi" if planner == "cem" else "cem", "model_cls", "role"]
    build = _variant(_build, drop, planner=planner, hybrid=hybrid)
    CONTROLLERS.register(name, build, description=description, uses_images=True,
                         checkpoint_roles={"world_model": ("vjepa_ac",)})  # fmt: skip


_register("vjepa-cem", "V-JEPA 2-AC planner: CEM on the L1 latent goal energy", "cem", False)
_register("vjepa-cem-hybrid", "V-JEPA 2-AC CEM + the FK end-effector goal term", "cem", True)
_register("vjepa-mppi", "MPPI on the V-JEPA 2-AC latent goal energy", "mppi", False)
_register("vjepa-mppi-hybrid", "MPPI on the V-JEPA 2-AC hybrid goal cost", "mppi", True)
