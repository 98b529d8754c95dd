"""The hybrid goal cost for any pretrained world model: latent goal energy + FK goal distance.

A pretrained video world model (V-JEPA 2-AC, DINO-WM, ...) plans toward a goal image: its
energy is the distance between the predicted latent at the end of the horizon and the goal
image's latent. The paper's hybrid (Sec. "Hybrid modeling benefits pretrained world-model
planning", Appendix "V-JEPA2 and DINO-WM experiment details") adds the robot's kinematics:
the candidate joint velocities are integrated into the joint trajectory q_hat (as F_k does)
and the end-effector position at the end of the horizon, by forward kinematics, is pulled to
the goal position:

    J(u) = w_latent * mean|z_hat_{t+H} - z_g|  +  w_ee * ||p_ee(q_hat_{t+H}) - p_goal||_2

The kinematic term alone drives the hand along the straight line to the goal, blind to
obstacles; the latent term carries what the model learned from the data (e.g. going around
them). With ``w_ee = 0`` the cost is the latent-only planner's.

Pieces (all batched over the N candidates, any device and dtype):

- pure functions: :func:`latent_goal_energy`, :func:`integrate_joints`,
  :func:`ee_goal_distance`;
- :class:`HybridGoalCost`: the total as a terminal cost ``(rollout, state) -> (N,)``, which
  both planners take: :class:`~tactic.planners.cem.CEM` as its cost, :class:`~tactic.planners.
  mppi.MPPI` as ``terminal=`` with :meth:`HybridGoalCost.step_cost` as the per-step cost;
- :func:`with_kinematics`: wraps a rollout model whose rollout has latents but no joint
  trajectory, adding q_hat (integrated from the candidates) and the end-effector positions.

The rollout TensorDict (N, H) must hold ``"latent"`` (N, H, ...) and ``"z_goal"`` (the goal
latent, expanded to the same shape); joints ``"q"`` (N, H, n) or commanded velocities ``"qd"``
(integrated with ``dt`` from ``state[keys.Q]``); optionally ``"ee_pos"`` (N, H, 3), else FK.
The goal position is read from the state at ``goal_key`` (default ``keys.GOAL_POS``).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from tactic import keys
    >>> from tactic.robots import load_robot
    >>> robot = load_robot("kinova3").float()
    >>> q = torch.zeros(4, 3, 7)                                   # (N, H, n) q_hat
    >>> roll = TensorDict({"q": q, "latent": torch.zeros(4, 3, 5),
    ...                    "z_goal": torch.ones(4, 3, 5)}, [4, 3])
    >>> p_goal = robot.ee_pose(torch.zeros(7))[0]                  # the hand's own position
    >>> cost = HybridGoalCost(robot, HybridGoalConfig(w_ee=2.0))
    >>> cost.terms(roll, TensorDict({keys.GOAL_POS: p_goal}, []))["ee"]
    tensor([0., 0., 0., 0.])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.planners.costs import joint_limit_cost
from tactic.planners.hybrid import R_LATENT, R_Z_GOAL
from tactic.planners.interfaces import RolloutModel, is_latent
from tactic.planners.rollout import R_DQ, R_EE_POS, R_Q, R_QD


@dataclass
class HybridGoalConfig:
    """Weights of the goal cost of a pretrained world model (latent-only: ``w_ee = 0``).

    ``w_ee`` is per metre of end-effector distance; the latent energy is a mean absolute
    difference of layer-normalised tokens (order 1 far from the goal). The default 1.0 is a
    starting point, not a tuned value: the paper tunes the weights on 5 start/goal
    configurations that are not test seeds and then freezes them (docs/pretrained.md).
    """

    w_latent: float = 1.0  # weight of mean|z_hat_{t+H} - z_g| (the V-JEPA 2-AC energy)
    w_ee: float = 1.0  # w_ee, 1/m: weight of ||p_ee(q_hat_{t+H}) - p_goal|| (0: latent only)
    # soft joint limits on q_hat, per step (not in V-JEPA 2-AC's recipe; 0: off)
    w_lim: float = 0.0
    goal_key: tuple = keys.GOAL_POS  # the state entry holding p_goal (3,), m


def latent_goal_energy(z_hat: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
    """V-JEPA 2-AC's planning energy: mean absolute difference to the goal latent.

    Args:
        z_hat: (N, ...) predicted latents at the end of the horizon (e.g. (N, P, d)).
        z_goal: the goal latent, broadcastable to ``z_hat`` (e.g. (P, d)).

    Returns:
        (N,) ``mean |z_hat - z_goal|`` over all but the first dimension.
    """
    return (z_hat - z_goal).abs().flatten(1).mean(-1)


def integrate_joints(q0: torch.Tensor, actions: torch.Tensor, dt: float) -> torch.Tensor:
    """The kinematic joint rollout of F_k: ``q_{t+i+1} = q_{t+i} + dt u_{t+i}``.

    Args:
        q0: (n,) joints at time t, rad. actions: (N, H, n) joint velocities, rad/s. dt: s.

    Returns:
        (N, H, n) q_hat_{t+1..t+H}, rad.
    """
    return q0.to(actions) + torch.cumsum(dt * actions, dim=-2)


def ee_goal_distance(robot, q: torch.Tensor, p_goal: torch.Tensor) -> torch.Tensor:
    """End-effector distance to the goal by forward kinematics, ``||p_ee(q) - p_goal||_2``.

    Args:
        robot: a :class:`~tactic.robots.Robot` (its dtype and device).
        q: (..., n) joints, rad. p_goal: (3,) m, base frame.

    Returns:
        (...) m; exactly 0 where ``p_ee(q) == p_goal``.
    """
    p = robot.ee_pose(q.to(robot.q_min))[0]
    return (p - p_goal.to(p)).norm(dim=-1).to(q.dtype)


class HybridGoalCost:
    """``w_latent * latent energy + w_ee * FK goal distance`` of a rollout, (N,).

    Args:
        robot: kinematics (FK of the final joints when the rollout has no ``ee_pos``).
        cfg: weights and the goal key.
        dt: s, the rollout's step, to integrate ``qd`` when the rollout has no ``q``.

    Attributes:
        last_terms: the (N,) terms of the last call (for statistics).
    """

    def __init__(self, robot, cfg: HybridGoalConfig | None = None, dt: float | None = None):
        self.robot, self.cfg, self.dt = robot, cfg or HybridGoalConfig(), dt
        self.last_terms: dict[str, torch.Tensor] = {}

    def joints(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        """(N, H, n) q_hat: the rollout's ``q``, or its ``qd`` integrated from ``state``."""
        if R_Q in rollout.keys():
            return rollout.get(R_Q)
        if self.dt is None:
            raise ValueError("the rollout has no joint trajectory 'q': give dt to integrate 'qd'")
        return integrate_joints(state.get(keys.Q), rollout.get(R_QD), self.dt)

    def terms(self, rollout: TensorDictBase, state: TensorDictBase) -> dict[str, torch.Tensor]:
        """The weighted (N,) terms: ``latent``, and ``ee`` / ``lim`` when their weight is not 0."""
        c = self.cfg
        if R_Z_GOAL not in rollout.keys():
            raise KeyError("the rollout has no goal latent: set the model's goal (set_goal) first")
        z = rollout.get(R_LATENT)
        out = {"latent": c.w_latent * latent_goal_energy(z[:, -1], rollout.get(R_Z_GOAL)[:, -1])}
        if c.w_ee:
            p_goal = state.get(c.goal_key)
            if R_EE_POS in rollout.keys():
                p = rollout.get(R_EE_POS)[:, -1]
                d = (p - p_goal.to(p)).norm(dim=-1).to(z.dtype)
            else:
                d = ee_goal_distance(self.robot, self.joints(rollout, state)[:, -1], p_goal)
            out["ee"] = c.w_ee * d.to(z.dtype)
        if c.w_lim:
            out["lim"] = self.step_cost(rollout, state).sum(-1)
        return out

    def __call__(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        t = self.terms(rollout, state)
        self.last_terms = t
        return torch.stack(list(t.values())).sum(0)

    def step_cost(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        """Per-step (N, H) part: ``w_lim`` soft joint limits (zeros when ``w_lim = 0``); the
        per-step cost to hand :class:`~tactic.planners.mppi.MPPI` beside ``terminal=self``."""
        q = self.joints(rollout, state)
        if not self.cfg.w_lim:
            return q.new_zeros(q.shape[:2])
        lo, hi = self.robot.q_min.to(q), self.robot.q_max.to(q)
        return self.cfg.w_lim * joint_limit_cost(q, lo, hi)

    def mppi_terminal(self) -> Callable[[TensorDictBase, TensorDictBase], torch.Tensor]:
        """The goal terms without the per-step joint-limit part (MPPI sums that itself)."""

        def terminal(rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
            t = self.terms(rollout, state)
            t.pop("lim", None)
            self.last_terms = t
            return torch.stack(list(t.values())).sum(0)

        return terminal


class _Kinematic:
    """A rollout model whose rollouts gain the kinematic joint trajectory and EE positions."""

    def __init__(self, model: RolloutModel, robot, dt: float) -> None:
        self.model, self.robot, self.dt = model, robot, dt

    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        td = self.model.rollout(state, actions)
        if R_Q not in td.keys():
            q = integrate_joints(state.get(keys.Q), actions, self.dt)
            td.set(R_Q, q)
            td.set(R_QD, actions)
            td.set(R_DQ, self.dt * actions)
        if R_EE_POS not in td.keys():
            q = td.get(R_Q)
            td.set(R_EE_POS, self.robot.ee_pose(q.to(self.robot.q_min))[0].to(q))
        return td


class _LatentKinematic(_Kinematic):
    """:class:`_Kinematic` around a latent rollout model (its context calls pass on)."""

    def observe(self, obs, last_action=None) -> None:
        self.model.observe(obs, last_action)

    def set_goal(self, goal_obs) -> None:
        self.model.set_goal(goal_obs)

    def latest_latent(self) -> torch.Tensor:
        return self.model.latest_latent()

    def reset(self) -> None:
        self.model.reset()

    def rescore(self, state, actions, rollout, costs, total_cost) -> torch.Tensor:
        return self.model.rescore(state, actions, rollout, costs, total_cost)


def with_kinematics(model: RolloutModel, robot, dt: float) -> RolloutModel:
    """Wrap ``model`` so that its rollouts also hold the kinematic joint trajectory q_hat
    (``q``, ``qd``, ``dq``, integrated with ``dt`` s from ``state[keys.Q]``) and the FK
    end-effector positions ``ee_pos``, where they lack them.

    The wrapper is a :class:`~tactic.planners.interfaces.LatentRolloutModel` exactly when
    ``model`` is one.
    """
    return _LatentKinematic(model, robot, dt) if is_latent(model) else _Kinematic(model, robot, dt)


__all__ = [
    "HybridGoalConfig",
    "HybridGoalCost",
    "ee_goal_distance",
    "integrate_joints",
    "latent_goal_energy",
    "with_kinematics",
]
