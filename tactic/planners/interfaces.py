"""The interfaces the planner and the evaluation loop call, declared as Protocols.

Four roles, each checked structurally (``isinstance`` works on any object with the right
members, no base class needed):

- :class:`RolloutModel`: predicts what N candidate joint-velocity sequences would do, in
  one batched call. The analytical kinematics (:class:`~tactic.planners.rollout.
  KinematicRollout`, F_k) is one; a user's world model is another.
- :class:`LatentRolloutModel`: a rollout model with a latent context. The planner module
  feeds it every observation (:meth:`~LatentRolloutModel.observe`), the goal observation
  (:meth:`~LatentRolloutModel.set_goal`) and episode starts (:meth:`~LatentRolloutModel.
  reset`); MPPI lets it re-score its candidates (:meth:`~LatentRolloutModel.rescore`,
  two-fidelity planning). :class:`~tactic.planners.hybrid.HybridRollout` is one.
- :class:`Planner`: what the planner module drives: ``reset`` and ``step(state) -> (m, n)``
  actions; :class:`~tactic.planners.mppi.MPPI` and :class:`~tactic.planners.cem.CEM`.
- :class:`Controller`: what an episode loop drives: ``reset`` at the start, then one call
  per control step that writes :data:`tactic.keys.ACTION`. The MPPI planner module
  (:class:`~tactic.planners.controller.PlannerModule`) is one; a baseline policy (TD-MPC2,
  Diffusion Policy, ...) is one without being a planner.

Examples:
    >>> from tactic.planners.interfaces import Controller, LatentRolloutModel, RolloutModel
    >>> from tactic.planners.rollout import KinematicRollout
    >>> from tactic.robots import load_robot
    >>> model = KinematicRollout(load_robot("kinova3"))
    >>> isinstance(model, RolloutModel), isinstance(model, LatentRolloutModel)
    (True, False)
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase


@runtime_checkable
class RolloutModel(Protocol):
    """Batched prediction of candidate action sequences."""

    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """Predict ``actions`` from ``state``.

        Args:
            state: the current observation (batch ``()``), with :data:`tactic.keys.Q` (n,)
                rad and :data:`tactic.keys.TACTILE` (N_s,) N, and the planner's contact
                entries (:data:`tactic.keys.PLAN`) when a contact is active.
            actions: (N, H, n) joint velocities, rad/s, one sequence per particle.

        Returns:
            A TensorDict with batch size (N, H) holding whatever the cost reads (for the
            kinematic costs: ``q``, ``qd``, ``dq``, ``ee_pos``, ``ee_rot``, ``contact_jn``;
            see :mod:`tactic.planners.rollout`).
        """
        ...


@runtime_checkable
class LatentRolloutModel(RolloutModel, Protocol):
    """A rollout model with a latent context, a latent goal and optional re-scoring."""

    def observe(self, obs: TensorDictBase, last_action: torch.Tensor | None = None) -> None:
        """Add the newest observation to the context.

        Args:
            obs: the observation entries (:data:`tactic.keys.OBS`, batch ``()``).
            last_action: (n,) rad/s, the action executed since the previous observation;
                None at the episode start.
        """
        ...

    def set_goal(self, goal_obs: TensorDictBase) -> None:
        """Encode the goal observation (batch ``()``) into the latent goal."""
        ...

    def latest_latent(self) -> torch.Tensor:
        """(d_z,) the latent of the newest observed observation (progress heads read it)."""
        ...

    def reset(self) -> None:
        """Forget the context and the goal (episode start)."""
        ...

    def rescore(
        self,
        state: TensorDictBase,
        actions: torch.Tensor,
        rollout: TensorDictBase,
        costs: torch.Tensor,
        total_cost: Callable[[TensorDictBase], torch.Tensor],
    ) -> torch.Tensor:
        """Re-score candidates after the first scoring (two-fidelity planning).

        Args:
            state: as for :meth:`rollout`.
            actions: (N, H, n) rad/s, the candidates.
            rollout: their (N, H) rollout from :meth:`rollout`.
            costs: (N,) their total costs.
            total_cost: the planner's total cost of a rollout TensorDict (N', H) -> (N',).

        Returns:
            (N,) costs; return ``costs`` unchanged to keep the first scoring.
        """
        ...


@runtime_checkable
class Planner(Protocol):
    """A receding-horizon planner as :class:`~tactic.planners.controller.PlannerModule` drives
    it: :class:`~tactic.planners.mppi.MPPI` and :class:`~tactic.planners.cem.CEM` are two.

    Attributes:
        robot: the kinematics it plans for (sizes the observation checks).
        model: its :class:`RolloutModel` (a :class:`LatentRolloutModel` is fed every
            observation and the goal by the planner module).
    """

    robot: object
    model: RolloutModel

    def reset(self) -> None:
        """Forget the plan (episode start)."""
        ...

    def step(self, state: TensorDictBase) -> torch.Tensor:
        """Plan from ``state`` (batch ``()``); return the (m, n) actions to execute, rad/s."""
        ...


@runtime_checkable
class Controller(Protocol):
    """A closed-loop policy as the episode loops drive it.

    Attributes:
        in_keys: the observation entries it reads (nested TensorDict keys).
        needs_goal_observation: whether :meth:`reset` wants the goal observation (a goal
            image for latent goal costs); when False the loop may pass None.
    """

    in_keys: Sequence

    @property
    def needs_goal_observation(self) -> bool: ...

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Start an episode (clear plans and histories; take the goal observation)."""
        ...

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Read one observation (batch ``()``); write :data:`tactic.keys.ACTION`, (n,)
        float32 joint velocities in rad/s, into it and return it."""
        ...


# isinstance against a runtime-checkable Protocol inspects every member (tens of us); the
# planner asks once per control step, so the answer is kept per model object
_LATENT: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def is_latent(model: object) -> bool:
    """``isinstance(model, LatentRolloutModel)``, remembered per (weak-referenceable) model."""
    try:
        known = _LATENT.get(model)
    except TypeError:  # not weak-referenceable or unhashable: ask every time
        return isinstance(model, LatentRolloutModel)
    if known is None:
        known = _LATENT[model] = isinstance(model, LatentRolloutModel)
    return known
