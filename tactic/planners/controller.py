"""Controllers by name, and the torchrl-facing planner module.

:class:`PlannerModule` is a ``TensorDictModuleBase``: it reads an observation TensorDict
(``in_keys``) and writes ``"action"``, so it drops into torchrl loops
(``env.rollout(n, policy=PlannerModule(...))``). It is not an ``MPCPlannerBase``: that base
class demands a batch-unlocked environment and steps it once per horizon step, which is the
per-step Python loop our rollout models avoid.

Registered controllers (``make_controller(name, **kwargs)``):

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

(*) the value term is used when a value checkpoint is given or shipped. Learned variants
take ``world_model=``, ``draft=`` and ``value=`` checkpoint paths; by default they load the
shipped ones from ``checkpoints/`` (see the model cards there).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.planners.costs import KinematicCost, KinematicCostConfig
from tactic.planners.hybrid import HybridConfig, HybridCost, HybridRollout, value_terminal
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout
from tactic.robots import Robot, load_robot


class PlannerModule(TensorDictModuleBase):
    """Receding-horizon wrapper of :class:`MPPI` with torchrl module semantics.

    Executes the first ``n_execute`` actions of each plan before replanning (queued).
    Call :meth:`reset` at the start of every episode.
    """

    in_keys = [keys.Q, keys.QD, keys.TACTILE, keys.GOAL_POS, keys.GOAL_QUAT]
    out_keys = [keys.ACTION]

    def __init__(self, mppi: MPPI) -> None:
        super().__init__()
        self.mppi = mppi
        self._queue: list[torch.Tensor] = []
        self._last: torch.Tensor | None = None

    @property
    def needs_goal_observation(self) -> bool:
        """Whether :meth:`reset` wants the goal observation (latent goal cost)."""
        return hasattr(self.mppi.model, "set_goal")

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Start an episode: clear the plan, the latent history, and set the goal."""
        self.mppi.reset()
        self._queue, self._last = [], None
        model = self.mppi.model
        if hasattr(model, "reset"):
            model.reset()
        if goal_observation is not None and hasattr(model, "set_goal"):
            model.set_goal(goal_observation)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observe = getattr(self.mppi.model, "observe", None)
        if observe is not None:  # latent models: every observation enters the context
            observe(tensordict.select(keys.OBS), self._last)
        if not self._queue:
            self._queue = list(self.mppi.step(tensordict).unbind(0))
        action = self._queue.pop(0).to(torch.float32)
        self._last = action
        tensordict.set(keys.ACTION, action.to(tensordict.device))
        return tensordict


@dataclasses.dataclass
class ControllerSpec:
    """What a named controller is made of."""

    description: str
    build: Callable[..., PlannerModule]
    uses_images: bool = False


def _kinematic(
    use_shaping: bool,
    use_qp: bool,
    robot: Robot | None = None,
    mppi: MPPIConfig | None = None,
    cost: KinematicCostConfig | None = None,
    dtype: torch.dtype = torch.float32,
    device: str | torch.device = "cpu",
    self_collision: bool = True,
    **_: object,
) -> PlannerModule:
    robot = (robot or load_robot("kinova3")).to(device=device, dtype=dtype)
    mcfg = dataclasses.replace(mppi or MPPIConfig())
    mcfg.shaping = dataclasses.replace(mcfg.shaping, use_shaping=use_shaping, use_qp=use_qp)
    ccfg = cost or KinematicCostConfig(f_safe=mcfg.shaping.f_safe, f_min=mcfg.shaping.f_min)
    coll = _load_self_collision(dtype, device) if self_collision else None
    model = KinematicRollout(robot, dt=mcfg.dt, f_min=mcfg.shaping.f_min)
    return PlannerModule(MPPI(robot, model, KinematicCost(robot, ccfg, coll), mcfg))


def _load_self_collision(dtype, device):
    """The shipped self-collision classifier as a cost ``q (..., n) -> (...)`` (c_coll)."""
    from tactic.planners.collision import load_self_collision, self_collision_cost

    net = load_self_collision().to(device=device, dtype=dtype)
    return lambda q: self_collision_cost(net, q)


CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"
DEFAULT_CKPT = {
    "world_model": "world_model_cpu.ckpt",
    "world_model_notac": "world_model_notac.ckpt",
    "world_model_notacnomask": "world_model_notacnomask.ckpt",
    "draft": "draft_cpu.ckpt",
    "value": "value_iql.ckpt",
}


def _checkpoint(path: str | Path | None, which: str, required: bool = True) -> Path | None:
    p = Path(path) if path is not None else CHECKPOINTS / DEFAULT_CKPT[which]
    if p.is_file():
        return p
    if not required and path is None:
        return None
    raise FileNotFoundError(
        f"{which} checkpoint {p} not found: pass its path, or train it (see "
        f"checkpoints/*.md and configs/maze/ for the commands: tactic fit --config ...)"
    )


def _hybrid(
    use_kinematics: bool = True,
    use_shaping: bool = True,
    use_qp: bool = True,
    use_value: bool = True,
    world_variant: str = "world_model",
    world_model: str | Path | None = None,
    draft: str | Path | None = None,
    value: str | Path | None = None,
    robot: Robot | None = None,
    mppi: MPPIConfig | None = None,
    cost: KinematicCostConfig | None = None,
    hybrid: HybridConfig | None = None,
    device: str | torch.device = "cpu",
    self_collision: bool = True,
    **_: object,
) -> PlannerModule:
    from tactic.models import DraftWorldModel, WorldModel
    from tactic.models.value import GoalConditionedIQL

    robot = (robot or load_robot("kinova3")).to(device=device, dtype=torch.float32)
    mcfg = dataclasses.replace(mppi or MPPIConfig())
    mcfg.shaping = dataclasses.replace(mcfg.shaping, use_shaping=use_shaping, use_qp=use_qp)
    ccfg = cost or KinematicCostConfig(f_safe=mcfg.shaping.f_safe, f_min=mcfg.shaping.f_min)
    hcfg = dataclasses.replace(hybrid or HybridConfig(), use_kinematics=use_kinematics)
    world = WorldModel.load(_checkpoint(world_model, world_variant), map_location=device)
    draft_path = _checkpoint(draft, "draft", required=False)
    draft_model = None
    if draft_path is not None and world_variant == "world_model":
        draft_model = DraftWorldModel.load(draft_path, map_location=device)
        world = draft_model.full  # the draft was distilled from (and carries) this model
    terminal = None
    # the shipped value scores the full model's latents; ablation models have their own
    # latent size, so they get no value term unless one trained on them is passed
    own_value = value is not None or world_variant == "world_model"
    value_path = _checkpoint(value, "value", required=False) if use_value and own_value else None
    if value_path is not None:
        iql = GoalConditionedIQL.load(value_path, latent_dim=world.latent_dim, map_location=device)
        terminal = value_terminal(iql, hcfg.lambda_v)
    coll = _load_self_collision(torch.float32, device) if self_collision else None
    model = HybridRollout(robot, world, draft_model, hcfg, dt=mcfg.dt, f_min=mcfg.shaping.f_min)
    cost_fn = HybridCost(robot, KinematicCost(robot, ccfg, coll), hcfg, use_ee=use_kinematics)
    return PlannerModule(MPPI(robot, model, cost_fn, mcfg, terminal=terminal))


def _learned(description: str, **fixed) -> ControllerSpec:
    return ControllerSpec(description, lambda **kw: _hybrid(**{**kw, **fixed}), uses_images=True)


CONTROLLERS: dict[str, ControllerSpec] = {
    "tactic": _learned("TACTIC: hybrid rollouts, contact-aware sampling, QP, two-fidelity"),
    "tactic-l": _learned("TACTIC-L: latent rollouts only", use_kinematics=False),
    "tactic-nocasa": _learned(
        "TACTIC with the base STORM sampler", use_shaping=False, use_qp=False
    ),
    "tactic-noqp": _learned("TACTIC without the safety QP", use_qp=False),
    "tactic-notac": _learned(
        "TACTIC, world model without tactile input", world_variant="world_model_notac"
    ),
    "tactic-notacnomask": _learned(
        "TACTIC, world model without tactile and mask", world_variant="world_model_notacnomask"
    ),
    "tactic-novalue": _learned("TACTIC without the terminal value", use_value=False),
    "tactic-k": ControllerSpec(
        "TACTIC-K: kinematic rollouts with contact-aware shaping and the safety QP",
        lambda **kw: _kinematic(True, True, **kw),
    ),
    "tactic-k-noqp": ControllerSpec(
        "TACTIC-K with contact-aware shaping but without the safety QP",
        lambda **kw: _kinematic(True, False, **kw),
    ),
    "tactic-k-nocasa": ControllerSpec(
        "TACTIC-K with the base STORM sampler (no shaping, no QP)",
        lambda **kw: _kinematic(False, False, **kw),
    ),
}


def make_controller(name: str, **kwargs) -> PlannerModule:
    """Build a registered controller by name.

    Raises:
        KeyError: for an unknown name, listing the registered ones.
    """
    if name not in CONTROLLERS:
        raise KeyError(f"unknown controller {name!r}; known controllers: {sorted(CONTROLLERS)}")
    return CONTROLLERS[name].build(**kwargs)
