"""Minimal implementations of the planner's interfaces (:mod:`tactic.planners.interfaces`).

Each is the smallest object that satisfies its Protocol, for tests of the code that calls
the interface (the planner, the planner module, the episode loops) and as a template for a
user's own model or policy:

- :class:`JointIntegrator`: a :class:`~tactic.planners.interfaces.RolloutModel` that
  integrates joint velocities (no kinematics, no contacts); plan with it and
  :func:`joint_target_cost`.
- :class:`RecordingLatentModel`: a :class:`~tactic.planners.interfaces.LatentRolloutModel`
  that records which of ``observe``/``set_goal``/``reset``/``rescore`` were called.
- :class:`JointPController`: a :class:`~tactic.planners.interfaces.Controller` that is not
  a planner: a joint-space P-controller toward a fixed configuration.

Examples:
    >>> import torch
    >>> from tactic.planners.interfaces import Controller, RolloutModel
    >>> isinstance(JointIntegrator(), RolloutModel)
    True
    >>> isinstance(JointPController(torch.zeros(7)), Controller)
    True
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.planners.rollout import R_DQ, R_Q, R_QD


class JointIntegrator:
    """Rollout model ``q_{t+i+1} = q_{t+i} + dt u_{t+i}`` from ``state[keys.Q]``.

    Writes ``q``, ``qd`` and ``dq`` (each (N, H, n)); enough for :func:`joint_target_cost`,
    not for the kinematic costs (no end-effector pose, no contact rows).

    Args:
        dt: s, the step of the integration.
    """

    def __init__(self, dt: float = 0.025) -> None:
        self.dt = dt
        self.calls = 0  # rollouts so far

    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """(N, H) rollout of ``actions`` (N, H, n) rad/s."""
        self.calls += 1
        dq = self.dt * actions
        q = state.get(keys.Q).to(actions) + torch.cumsum(dq, dim=-2)
        return TensorDict({R_Q: q, R_QD: actions, R_DQ: dq}, batch_size=actions.shape[:2])


def joint_target_cost(
    target: torch.Tensor,
) -> Callable[[TensorDictBase, TensorDictBase], torch.Tensor]:
    """Per-step cost ``||q_hat - q_target||^2`` (rad^2), (N, H), for a (n,) target."""

    def cost(rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        q = rollout.get(R_Q)
        return (q - target.to(q)).square().sum(-1)

    return cost


class RecordingLatentModel(JointIntegrator):
    """A latent rollout model that records the interface calls it receives.

    Attributes:
        calls_by_name: ``{"observe": k, "set_goal": k, "reset": k, "rescore": k}``.
        observed: the observations passed to ``observe``; ``goal``: the last goal.
        last_actions: the ``last_action`` arguments of ``observe``.
    """

    def __init__(self, dt: float = 0.025) -> None:
        super().__init__(dt)
        self.calls_by_name = {"observe": 0, "set_goal": 0, "reset": 0, "rescore": 0}
        self.observed: list[TensorDictBase] = []
        self.last_actions: list[torch.Tensor | None] = []
        self.goal: TensorDictBase | None = None

    def observe(self, obs: TensorDictBase, last_action: torch.Tensor | None = None) -> None:
        self.calls_by_name["observe"] += 1
        self.observed.append(obs)
        self.last_actions.append(last_action)

    def set_goal(self, goal_obs: TensorDictBase) -> None:
        self.calls_by_name["set_goal"] += 1
        self.goal = goal_obs

    def latest_latent(self) -> torch.Tensor:
        """The newest observation's joint positions stand in for its latent."""
        return self.observed[-1].get(keys.Q)

    def reset(self) -> None:
        self.calls_by_name["reset"] += 1
        self.goal = None

    def rescore(
        self,
        state: TensorDictBase,
        actions: torch.Tensor,
        rollout: TensorDictBase,
        costs: torch.Tensor,
        total_cost: Callable[[TensorDictBase], torch.Tensor],
    ) -> torch.Tensor:
        """Re-score every candidate with ``total_cost`` (the same model: the same costs)."""
        self.calls_by_name["rescore"] += 1
        return total_cost(rollout)


class JointPController(TensorDictModuleBase):
    """Joint-space P-controller ``qd = clip(gain (q_target - q), -qd_max, qd_max)``.

    A ``TensorDictModuleBase`` (as torchrl wants of a policy with in/out keys), so it runs in
    ``env.rollout(n, policy=...)``; it has no planner, rollout model or cost.

    Args:
        target: (n,) joint configuration, rad.
        gain: 1/s.
        qd_max: rad/s, symmetric velocity limit (a scalar or (n,)).
    """

    in_keys = [keys.Q]
    out_keys = [keys.ACTION]

    def __init__(
        self, target: torch.Tensor, gain: float = 2.0, qd_max: float | torch.Tensor = 1.0
    ) -> None:
        super().__init__()
        self.target = target.float()
        self.gain = gain
        self.qd_max = torch.as_tensor(qd_max, dtype=torch.float32)
        self.resets = 0

    @property
    def needs_goal_observation(self) -> bool:
        return False

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        self.resets += 1

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        q = tensordict.get(keys.Q).float()
        qd = (self.gain * (self.target - q)).clamp(-self.qd_max, self.qd_max)
        tensordict.set(keys.ACTION, qd)
        return tensordict
