"""Controllers by name, and the torchrl-facing planner module.

:class:`PlannerModule` is a ``TensorDictModuleBase`` and a
:class:`~tactic.planners.interfaces.Controller`: it reads an observation TensorDict
(``in_keys``) and writes ``"action"``, so it drops into torchrl loops
(``env.rollout(n, policy=PlannerModule(...))``). It is not an ``MPCPlannerBase``: that base
class demands a batch-unlocked environment and steps it once per horizon step, which is the
per-step Python loop our rollout models avoid.

Registered controllers (``make_controller(name, task=env.task, **options)``):

===================  ===================================================================
tactic               hybrid F_k + F_l, contact-aware shaping + QP, two-fidelity, value*
tactic-l             TACTIC-L: latent rollouts only (joints from the decoder)
tactic-nocasa        TACTIC with the base STORM sampler (no shaping, no QP)
tactic-noqp          TACTIC with shaping but without the safety QP
tactic-notac         TACTIC on the world model trained without tactile input
tactic-notacnomask   TACTIC on the world model trained without tactile and mask
tactic-novalue       TACTIC without the terminal value term
tactic-k             TACTIC-K: kinematic rollouts, contact-aware shaping and safety QP
tactic-k-noqp        TACTIC-K without the safety QP (QP ablation)
tactic-k-nocasa      TACTIC-K with the base STORM sampler
===================  ===================================================================

(*) the value term is used when a value checkpoint is given or shipped.

Options (each variant accepts only those it uses; anything else is a ``TypeError``):

- ``task``: the :class:`~tactic.envs.task.TaskSpec` of the environment (``env.task``). Its
  F_safe and f_min replace those of the shaping/QP and of the force costs, its control period
  the planner's Delta t, its robot is loaded, and its ``goal_keys`` are read. Default: the
  Maze task on the default robot, with the configurations as given.
- ``robot``, ``mppi`` (:class:`MPPIConfig`), ``cost`` (:class:`KinematicCostConfig`),
  ``device``; ``dtype`` (kinematic variants); ``hybrid`` (:class:`HybridConfig`).
- ``self_collision``: True (the shipped classifier), False (no c_coll term) or a checkpoint.
- Learned variants: ``world_model=``, ``draft=`` and ``value=`` checkpoint paths, found by
  :func:`tactic.checkpoints.resolve_checkpoint` when not given (see the model cards in
  ``checkpoints/``).

The world model that runs is the one named. A draft (two-fidelity planning) is used only
if it was distilled from that world model (compared weight by weight): a draft named with
``draft=`` that was distilled from another model is refused with a ``ValueError``; the
*shipped* draft, when it does not match a ``world_model=`` given by the user, is ignored
with a warning (the full model then scores every particle); ``draft=False`` turns two-
fidelity planning off. The ablations refuse a world model trained with the modalities they
ablate (``tactic-notac``: tactile; ``tactic-notacnomask``: tactile or mask), and the full
variants one trained without them.
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.checkpoints import resolve_checkpoint
from tactic.planners.costs import KinematicCost, KinematicCostConfig
from tactic.planners.hybrid import HybridConfig, HybridCost, HybridRollout, value_terminal
from tactic.planners.interfaces import Controller, Planner, is_latent
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout
from tactic.registry import Entry, Registry
from tactic.robots import DEFAULT_ROBOT, Robot, load_robot

if TYPE_CHECKING:  # importing tactic.envs loads the simulator; the planners do not need it
    from tactic.envs.task import TaskSpec

log = logging.getLogger(__name__)

# the Maze task's goal: an end-effector pose
MAZE_GOAL_KEYS = (keys.GOAL_POS, keys.GOAL_QUAT)
# observation entries checked for finiteness when present (besides q, tactile and the goal)
_CHECKED_OBS = (keys.QD, keys.DEPTH, keys.PROXIMITY)


@dataclasses.dataclass
class SubgoalSchedule:
    """An ordered subgoal sequence and its active index (paper, "Progress Variables and
    Subgoals"): the index advances when the progress predicted from the newest latent is
    within ``delta`` of the active subgoal's, ``||xi_t - xi_g^(g)|| <= delta_xi``.

    Attributes:
        progress: (G, d_g) the subgoals' progress variables xi_g^(1..G).
        observations: G goal observations (each embedded into the latent goal when active).
        delta: delta_xi, the switching threshold (task units of xi).
        predict: progress heads, latent (d_z,) -> xi (d_g,), e.g.
            ``GoalConditionedIQL.predict_progress``.
        index: the active subgoal g.
    """

    progress: torch.Tensor
    observations: list
    delta: float
    predict: Callable[[torch.Tensor], torch.Tensor]
    index: int = 0

    def __post_init__(self) -> None:
        if len(self.observations) != len(self.progress) or len(self.progress) == 0:
            raise ValueError(
                f"{len(self.progress)} subgoal progress values but {len(self.observations)} "
                "goal observations: give one observation per subgoal"
            )

    def update(self, z: torch.Tensor) -> bool:
        """Advance on latent ``z`` (d_z,); returns whether the active subgoal changed."""
        from tactic.models.value import advance_subgoal

        with torch.no_grad():
            xi = self.predict(z).reshape(-1).to(self.progress)
        g = advance_subgoal(xi, self.progress, self.index, self.delta)
        changed, self.index = g != self.index, g
        return changed


class PlannerModule(TensorDictModuleBase):
    """Receding-horizon wrapper of a planner (:class:`MPPI`, or any
    :class:`~tactic.planners.interfaces.Planner`) with torchrl module semantics.

    Executes the first ``n_execute`` actions of each plan before replanning (queued).
    Call :meth:`reset` at the start of every episode. Every call checks its observation
    first: the tactile vector must have the robot's taxel count, q and qd its joint count,
    and q, qd, tactile, the goal entries, depth and proximity (those present) must be
    finite; a bad input is named in the ``ValueError``.

    Args:
        mppi: the planner (MPPI, CEM, ...).
        in_keys: the entries read (default: q, qd, tactile and the Maze goal pose).
        goal_keys: the goal entries among them (checked for finiteness).
    """

    out_keys = [keys.ACTION]

    def __init__(
        self,
        mppi: Planner,
        in_keys: Sequence | None = None,
        goal_keys: Sequence = MAZE_GOAL_KEYS,
    ) -> None:
        super().__init__()
        self.mppi = mppi
        self.goal_keys = tuple(goal_keys)
        self.in_keys = (
            list(in_keys)
            if in_keys is not None
            else [keys.Q, keys.QD, keys.TACTILE, *self.goal_keys]
        )
        robot = mppi.robot
        self._sizes = {keys.Q: robot.n_dof, keys.QD: robot.n_dof, keys.TACTILE: robot.n_taxels}
        self._checked = list(dict.fromkeys([*self._sizes, *self.goal_keys, *_CHECKED_OBS]))
        self._queue: list[torch.Tensor] = []
        self._last: torch.Tensor | None = None
        self.subgoals: SubgoalSchedule | None = None

    @property
    def needs_goal_observation(self) -> bool:
        """Whether :meth:`reset` wants the goal observation (latent goal cost)."""
        return is_latent(self.mppi.model)

    def reset(
        self,
        goal_observation: TensorDictBase | None = None,
        subgoals: SubgoalSchedule | None = None,
    ) -> None:
        """Start an episode: clear the plan, the latent history, and set the goal.

        With ``subgoals`` (long-horizon tasks) the latent goal is the active subgoal's
        observation instead, switched as the predicted progress reaches each subgoal.
        """
        self.mppi.reset()
        self._queue, self._last = [], None
        self.subgoals = subgoals
        model = self.mppi.model
        if subgoals is not None and not is_latent(model):
            raise ValueError("subgoals need a latent rollout model (a latent goal to switch)")
        if is_latent(model):
            model.reset()
            if subgoals is not None:
                subgoals.index = 0
                model.set_goal(subgoals.observations[0])
            elif goal_observation is not None:
                model.set_goal(goal_observation)

    def check_inputs(self, tensordict: TensorDictBase) -> None:
        """Refuse an observation of the wrong size or with non-finite entries.

        Sizes are metadata (no device work); finiteness is one sum over all checked entries
        (one host sync); only a failing observation is searched for the culprit.

        Raises:
            ValueError: naming the entry, its shape and the expected one, or the non-finite
                entry.
        """
        present = []
        for key in self._checked:
            t = tensordict.get(key, None)
            if t is None:
                continue
            n = self._sizes.get(key)
            if n is not None and (t.ndim != 1 or t.shape[0] != n):
                robot = self.mppi.robot
                what = "taxels" if key == keys.TACTILE else "joints"
                raise ValueError(
                    f"observation {_name(key)} has shape {tuple(t.shape)}; robot "
                    f"{robot.name!r} has {n} {what}: expected shape ({n},)"
                )
            if t.is_floating_point():
                present.append((key, t))
        if not present:
            return
        # a NaN or inf anywhere makes the sum non-finite; a finite sum proves all finite (a
        # sum that overflows from finite values is caught by the exact check below)
        total = torch.cat([t.reshape(-1) for _, t in present]).sum()
        if math.isfinite(float(total)):  # the one host sync
            return
        bad = [_name(k) for k, t in present if not bool(torch.isfinite(t).all())]
        if bad:
            raise ValueError(f"controller input {', '.join(bad)} contains NaN or inf")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.check_inputs(tensordict)
        model = self.mppi.model
        if is_latent(model):  # every observation enters the context
            model.observe(tensordict.select(keys.OBS), self._last)
            if self.subgoals is not None and self.subgoals.update(model.latest_latent()):
                model.set_goal(self.subgoals.observations[self.subgoals.index])
                self._queue = []  # replan for the new subgoal
        if not self._queue:
            self._queue = list(self.mppi.step(tensordict).unbind(0))
        action = self._queue.pop(0).to(torch.float32)
        self._last = action
        tensordict.set(keys.ACTION, action.to(tensordict.device))
        return tensordict


def _name(key) -> str:
    return "/".join(key) if isinstance(key, tuple) else str(key)


# ------------------------------------------------------------------ registry
@dataclasses.dataclass(frozen=True)
class ControllerInfo:
    """What a registered controller is (the registry entry's description and metadata)."""

    name: str
    description: str
    uses_images: bool


class ControllerRegistry(Registry[Controller]):
    """The controller :class:`~tactic.registry.Registry`; ``CONTROLLERS[name]`` gives its
    :class:`ControllerInfo` (``.uses_images``: whether the env must render images)."""

    def __getitem__(self, name: str) -> ControllerInfo:
        e: Entry = self.entry(name)
        return ControllerInfo(name, e.description, bool(e.meta.get("uses_images", False)))


CONTROLLERS = ControllerRegistry("controller")


def make_controller(name: str, /, **options: Any) -> Controller:
    """Build a registered controller by name (see the module docstring for the options).

    Raises:
        KeyError: for an unknown name, listing the registered ones.
        TypeError: for an option the variant does not accept, naming those it does.
    """
    task = options.get("task")
    if task is not None and getattr(task, "planner", ()):  # the task's tuned settings
        from tactic.planners.overrides import applicable, override_options

        for section, cfg in override_options(applicable(name, task.planner)).items():
            options.setdefault(section, cfg)  # an explicit configuration replaces them
    return CONTROLLERS.make(name, **options)


def _variant(build: Callable[..., PlannerModule], drop: Sequence[str] = (), **fixed: Any):
    """``build`` with the variant's ``fixed`` choices bound; its signature (what
    :meth:`Registry.make` checks options against) lists only the options left, less ``drop``
    (options the variant does not use)."""
    sig = inspect.signature(build)
    hidden = set(fixed) | set(drop)
    params = [p for p in sig.parameters.values() if p.name not in hidden]

    def make(**options: Any) -> PlannerModule:
        return build(**fixed, **options)

    make.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    make.__doc__ = build.__doc__
    return make


def default_task(robot: Robot | None = None) -> TaskSpec:
    """The Maze task on ``robot`` (default: :data:`~tactic.robots.DEFAULT_ROBOT`): what the
    controllers assume when built without ``task=``."""
    from tactic.envs.task import TaskSpec

    robot = robot or load_robot(DEFAULT_ROBOT)
    return TaskSpec("maze", robot.name, robot.n_dof, robot.n_taxels, goal_keys=MAZE_GOAL_KEYS)


def _setup(
    task: TaskSpec | None,
    robot: Robot | None,
    mppi: MPPIConfig | None,
    cost: KinematicCostConfig | None,
    use_shaping: bool,
    use_qp: bool,
    dtype: torch.dtype,
    device: str | torch.device,
) -> tuple[tuple, Robot, MPPIConfig, KinematicCostConfig]:
    """The goal keys, robot and planner/cost configurations of a variant on ``task``."""
    limits: dict[str, float] = {}  # the task's, when one is given
    if task is None:  # the Maze defaults (those of the configurations)
        robot = robot or load_robot(DEFAULT_ROBOT)
        goal_keys = MAZE_GOAL_KEYS
    else:
        robot = robot or load_robot(task.robot, skin=task.skin)
        if (robot.name, robot.n_dof, robot.n_taxels) != (task.robot, task.n_dof, task.n_taxels):
            raise ValueError(
                f"robot {robot.name!r} ({robot.n_dof} joints, {robot.n_taxels} taxels) does not "
                f"match task {task.name!r}: robot {task.robot!r}, {task.n_dof} joints, "
                f"{task.n_taxels} taxels"
            )
        limits = {"f_safe": task.f_safe, "f_min": task.f_min}
        goal_keys = tuple(task.goal_keys)
    robot = robot.to(device=device, dtype=dtype)
    mcfg = dataclasses.replace(mppi or MPPIConfig())
    if limits:
        mcfg.dt = task.control_dt
    mcfg.shaping = dataclasses.replace(
        mcfg.shaping, use_shaping=use_shaping, use_qp=use_qp, **limits
    )
    if cost is None:
        ccfg = KinematicCostConfig(f_safe=mcfg.shaping.f_safe, f_min=mcfg.shaping.f_min)
    else:
        ccfg = dataclasses.replace(cost, **limits)
    return goal_keys, robot, mcfg, ccfg


def _self_collision(
    option: bool | str | Path, robot: Robot, dtype: torch.dtype, device: str | torch.device
) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The self-collision cost ``q (..., n) -> (...)`` (c_coll): None for ``False``; the
    shipped classifier of ``robot`` for ``True``; else the checkpoint at ``option``."""
    from tactic.planners.collision import load_self_collision, self_collision_cost

    if option is False:
        return None
    path = None if option is True else option
    net = load_self_collision(path, robot=robot.name).to(device=device, dtype=dtype)
    return lambda q: self_collision_cost(net, q)


def _module(goal: tuple, mppi: MPPI) -> PlannerModule:
    return PlannerModule(mppi, [keys.Q, keys.QD, keys.TACTILE, *goal], goal_keys=goal)


def _kinematic(
    *,
    use_shaping: bool,
    use_qp: bool,
    task: TaskSpec | None = None,
    robot: Robot | None = None,
    mppi: MPPIConfig | None = None,
    cost: KinematicCostConfig | None = None,
    dtype: torch.dtype = torch.float32,
    device: str | torch.device = "cpu",
    self_collision: bool | str | Path = True,
) -> PlannerModule:
    """TACTIC-K: MPPI over the kinematic rollout model F_k."""
    goal, robot, mcfg, ccfg = _setup(task, robot, mppi, cost, use_shaping, use_qp, dtype, device)
    coll = _self_collision(self_collision, robot, dtype, device)
    model = KinematicRollout(robot, dt=mcfg.dt, f_min=mcfg.shaping.f_min)
    return _module(goal, MPPI(robot, model, KinematicCost(robot, ccfg, coll), mcfg))


# modalities (use_tactile, use_mask) each checkpoint role's world model is trained with
_MODALITIES = {
    "world_model": (True, True),
    "world_model_notac": (False, True),
    "world_model_notacnomask": (False, False),
}


def check_modalities(world, role: str, path: Path | str) -> None:
    """Refuse a world model whose input modalities are not those of ``role``'s variant.

    Raises:
        ValueError: e.g. a model that reads tactile input given to ``tactic-notac``.
    """
    hp = world.hparams
    got = (bool(hp.get("use_tactile", True)), bool(hp.get("use_mask", True)))
    want = _MODALITIES[role]
    if got != want:

        def say(flags):
            return f"tactile {'on' if flags[0] else 'off'}, mask {'on' if flags[1] else 'off'}"

        raise ValueError(
            f"world model {path} was trained with {say(got)}; this controller variant needs "
            f"one trained with {say(want)} (shipped: role {role!r})"
        )


# the terminal value trained on each world model's latents (checkpoint role of each)
VALUE_ROLES = {
    "world_model": "value",
    "world_model_notac": "value_notac",
    "world_model_notacnomask": "value_notacnomask",
}


def same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    """Whether two modules hold the same parameters and buffers (names, shapes, values)."""
    sa, sb = a.state_dict(), b.state_dict()
    if sa.keys() != sb.keys():
        return False
    return all(sa[k].shape == sb[k].shape and torch.equal(sa[k].cpu(), sb[k].cpu()) for k in sa)


def _hybrid(
    *,
    use_kinematics: bool,
    use_shaping: bool,
    use_qp: bool,
    use_value: bool,
    role: str,
    task: TaskSpec | None = None,
    world_model: str | Path | None = None,
    draft: str | Path | bool | None = None,
    value: str | Path | None = None,
    robot: Robot | None = None,
    mppi: MPPIConfig | None = None,
    cost: KinematicCostConfig | None = None,
    hybrid: HybridConfig | None = None,
    device: str | torch.device = "cpu",
    self_collision: bool | str | Path = True,
) -> PlannerModule:
    """TACTIC: MPPI over the hybrid rollout model (F_k + F_l, or F_l alone)."""
    from tactic.models import DraftWorldModel, WorldModel
    from tactic.models.value import GoalConditionedIQL

    dtype = torch.float32
    goal, robot, mcfg, ccfg = _setup(task, robot, mppi, cost, use_shaping, use_qp, dtype, device)
    hcfg = dataclasses.replace(hybrid or HybridConfig(), use_kinematics=use_kinematics)
    group = task.checkpoints if task is not None else None  # the task's model subfolder
    world_path = resolve_checkpoint(world_model, role, group=group)
    world = WorldModel.load(world_path, map_location=device)
    check_modalities(world, role, world_path)
    n_taxels = world.hparams.get("n_taxels", robot.n_taxels)
    if n_taxels != robot.n_taxels:
        raise ValueError(
            f"world model {world_path} reads {n_taxels} taxels; robot {robot.name!r} with "
            f"skin {robot.layout.name!r} has {robot.n_taxels}: the model was trained on another "
            f"skin layout. Use it on a task with that skin (the shipped models: maze-v0, skin "
            f"kinova-22) or train one on this task's data (tactic collect, then tactic fit)"
        )
    draft_model = None
    # the ablation models have no draft distilled from them
    if role == "world_model" and draft is not False:
        draft_path = resolve_checkpoint(
            None if draft is True else draft, "draft", required=draft is not None, group=group
        )
        if draft_path is not None:
            candidate = DraftWorldModel.load(draft_path, map_location=device)
            if same_weights(candidate.full, world):
                draft_model, world = candidate, candidate.full  # one copy of the weights
            elif draft is not None and draft is not True:
                raise ValueError(
                    f"draft {draft_path} was distilled from another world model than "
                    f"{world_path}: pass the draft distilled from this model, or draft=False "
                    f"to let the full model score every particle"
                )
            else:
                log.warning(
                    "ignoring the shipped draft %s: it was distilled from another world model "
                    "than %s, so the full model scores every particle (pass draft= a draft "
                    "distilled from it for two-fidelity planning, or draft=False)",
                    draft_path,
                    world_path,
                )
    terminal = None
    # each world model has its own value (trained on its latents: VALUE_ROLES); where a task
    # ships none for an ablation model, that variant runs without the value term
    value_path = None
    if use_value:
        value_path = resolve_checkpoint(value, VALUE_ROLES[role], required=False, group=group)
    if value_path is not None:
        iql = GoalConditionedIQL.load(value_path, latent_dim=world.latent_dim, map_location=device)
        terminal = value_terminal(iql, hcfg.lambda_v)
    coll = _self_collision(self_collision, robot, dtype, device)
    model = HybridRollout(robot, world, draft_model, hcfg, dt=mcfg.dt, f_min=mcfg.shaping.f_min)
    cost_fn = HybridCost(robot, KinematicCost(robot, ccfg, coll), hcfg, use_ee=use_kinematics,
                         goal_scale=world.hparams.get("goal_scale"))  # fmt: skip
    return _module(goal, MPPI(robot, model, cost_fn, mcfg, terminal=terminal))


def _learned(
    name: str,
    description: str,
    use_kinematics: bool = True,
    use_shaping: bool = True,
    use_qp: bool = True,
    use_value: bool = True,
    role: str = "world_model",
) -> None:
    drop = [] if use_value else ["value"]
    if role != "world_model":
        drop.append("draft")
    flags = dict(use_kinematics=use_kinematics, use_shaping=use_shaping, use_qp=use_qp)
    build = _variant(_hybrid, drop, use_value=use_value, role=role, **flags)
    # the shipped files this variant may load (hashed into its episodes' provenance)
    roles = {"world_model": (role,)}
    if role == "world_model":
        roles["draft"] = ("draft",)
    if use_value:
        roles["value"] = (VALUE_ROLES[role],)
    CONTROLLERS.register(name, build, description=description, uses_images=True,
                         checkpoint_roles=roles)  # fmt: skip


def _kin(name: str, description: str, use_shaping: bool, use_qp: bool) -> None:
    build = _variant(_kinematic, use_shaping=use_shaping, use_qp=use_qp)
    CONTROLLERS.register(name, build, description=description, uses_images=False)


_learned("tactic", "TACTIC: hybrid rollouts, contact-aware sampling, QP, two-fidelity")
_learned("tactic-l", "TACTIC-L: latent rollouts only", use_kinematics=False)
_learned("tactic-nocasa", "TACTIC with the base STORM sampler", use_shaping=False, use_qp=False)
_learned("tactic-noqp", "TACTIC without the safety QP", use_qp=False)
_learned("tactic-notac", "TACTIC, world model without tactile input", role="world_model_notac")
_learned(
    "tactic-notacnomask",
    "TACTIC, world model without tactile and mask",
    role="world_model_notacnomask",
)
_learned("tactic-novalue", "TACTIC without the terminal value", use_value=False)
_kin("tactic-k", "TACTIC-K: kinematic rollouts with contact-aware shaping and the safety QP",
     True, True)  # fmt: skip
_kin("tactic-k-noqp", "TACTIC-K with contact-aware shaping but without the safety QP",
     True, False)  # fmt: skip
_kin("tactic-k-nocasa", "TACTIC-K with the base STORM sampler (no shaping, no QP)",
     False, False)  # fmt: skip

# the baselines (sanity controllers, Diffusion Policy, DreamerV3, TD-MPC2) register themselves
# beside the planner variants
import tactic.baselines.diffusion_policy.controller  # noqa: E402, F401
import tactic.baselines.dreamerv3  # noqa: E402, F401
import tactic.baselines.sanity  # noqa: E402, F401
import tactic.baselines.tdmpc2  # noqa: E402, F401
import tactic.planners.dino  # noqa: E402, F401  (the DINO-WM planners, Granular)
import tactic.planners.vjepa  # noqa: E402, F401  (the V-JEPA 2-AC planners)
