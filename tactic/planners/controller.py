"""Controllers by name, and the torchrl-facing planner module.

:class:`PlannerModule` is a ``TensorDictModuleBase``: it reads an observation TensorDict
(``in_keys``) and writes ``"action"``, so it drops into torchrl loops
(``env.rollout(n, policy=PlannerModule(...))``). It is not an ``MPCPlannerBase``: that base
class demands a batch-unlocked environment and steps it once per horizon step, which is the
per-step Python loop our rollout models avoid.

Registered controllers (``make_controller(name)``):

==================  ====================================================================
tactic-k            TACTIC-K: kinematic rollouts, contact-aware shaping and safety QP
tactic-k-noqp       contact-aware shaping without the safety QP (QP ablation)
tactic-k-nocasa     base STORM sampler: no shaping, no QP (TACTIC-NoCaSa on F_k)
==================  ====================================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.planners.costs import KinematicCost, KinematicCostConfig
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

    def reset(self) -> None:
        self.mppi.reset()
        self._queue = []

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._queue:
            self._queue = list(self.mppi.step(tensordict).unbind(0))
        action = self._queue.pop(0)
        tensordict.set(keys.ACTION, action.to(torch.float32).to(tensordict.device))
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
    """The shipped self-collision classifier as a cost, or None if it is not available."""
    try:
        from tactic.planners.collision import load_self_collision, self_collision_cost
    except ImportError:
        return None
    try:
        net = load_self_collision().to(device=device, dtype=dtype)
    except FileNotFoundError:
        return None
    return lambda q: self_collision_cost(net, q)


CONTROLLERS: dict[str, ControllerSpec] = {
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
