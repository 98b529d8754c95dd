"""The cross-entropy method over action sequences: V-JEPA 2-AC's planner.

V-JEPA 2-AC (Assran et al., 2025, Sec. 4) plans by minimising its latent goal energy with
CEM: sample N action sequences from a diagonal Gaussian, score them with the world model,
refit the Gaussian to the ``top_k`` lowest-cost sequences, repeat a few iterations, execute
the first action of the mean (receding horizon). This is that loop, on any
:class:`~tactic.planners.interfaces.RolloutModel` and any cost ``(rollout, state) -> (N,)``
(:class:`~tactic.planners.hybrid_goal.HybridGoalCost` for the latent-only and the hybrid
energies). Samples are clipped to the robot's joint-speed box (V-JEPA 2-AC bounds its
end-effector steps instead; our actions are joint velocities).

The state (mean, std, random stream) lives in :class:`CEM`; the refit is the pure function
:func:`cem_refit`.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from tactic import keys
    >>> from tactic.robots import load_robot
    >>> from tactic.testing.fakes import JointIntegrator
    >>> robot = load_robot("kinova3").float()
    >>> target = torch.full((7,), 0.05)
    >>> def cost(roll, state):                                   # (N,) final joint error
    ...     return (roll.get("q")[:, -1] - target).square().sum(-1)
    >>> cem = CEM(robot, JointIntegrator(dt=0.1), cost, CEMConfig(horizon=2, seed=0))
    >>> state = TensorDict({keys.Q: torch.zeros(7)}, [])
    >>> cem.step(state).shape                                     # (n_execute, n) rad/s
    torch.Size([1, 7])
    >>> plan = cem.last_plan[None]                                # (1, H, n) the refit mean
    >>> float(cost(JointIntegrator(dt=0.1).rollout(state, plan), state)) < 1e-3
    True
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from tactic.planners.interfaces import RolloutModel, is_latent


@dataclass
class CEMConfig:
    """CEM settings; V-JEPA 2-AC's values in the comments (they plan on a GPU)."""

    horizon: int = 4  # H, steps of the rollout model (frames of a V-JEPA 2-AC model)
    n_samples: int = 100  # N (V-JEPA 2-AC: 800)
    top_k: int = 10  # elites the Gaussian is refit to (V-JEPA 2-AC: 10)
    iterations: int = 4  # refits per planning call (V-JEPA 2-AC: 10)
    init_std: float = 0.5  # rad/s, the sampling std per joint at each call's start
    min_std: float = 0.02  # rad/s, floor of the refit std
    momentum: float = 0.0  # share of the previous mean and std kept at each refit
    speed_fraction: float = 1.0  # samples clipped to +- speed_fraction * qd_max
    n_execute: int = 1  # control steps the first action is held before replanning
    warm_start: bool = True  # start the next call from the mean shifted by one step
    keep_mean: bool = True  # sample 0 of every iteration is the current mean itself
    seed: int = 0  # the sampling stream (re-seeded at reset: episodes are reproducible)


def cem_refit(samples: torch.Tensor, costs: torch.Tensor, top_k: int) -> tuple[torch.Tensor, ...]:
    """Mean and std of the ``top_k`` lowest-cost samples.

    Args:
        samples: (N, H, n) action sequences. costs: (N,). top_k: elites, <= N.

    Returns:
        ``(mean (H, n), std (H, n), elite indices (top_k,))``; the std is the population one.
    """
    k = min(int(top_k), samples.shape[0])
    idx = torch.topk(costs, k, largest=False).indices
    elites = samples[idx]
    return elites.mean(0), elites.std(0, unbiased=False), idx


class CEM:
    """Receding-horizon CEM with warm start.

    Args:
        robot: its joint-speed limits bound the samples (and it sizes the actions).
        model: a :class:`~tactic.planners.interfaces.RolloutModel`.
        cost: ``cost(rollout (N, H), state) -> (N,)`` total cost of each sample.
        cfg: settings.

    Attributes:
        mean, std: (H, n) the sampling distribution, rad/s.
        last_plan: (H, n) the mean after the last call's final refit.
        stats: cost statistics and timings of the last call.
    """

    def __init__(
        self,
        robot,
        model: RolloutModel,
        cost: Callable[[TensorDictBase, TensorDictBase], torch.Tensor],
        cfg: CEMConfig | None = None,
    ) -> None:
        self.robot, self.model, self.cost = robot, model, cost
        self.cfg = cfg or CEMConfig()
        if not 1 <= self.cfg.top_k <= self.cfg.n_samples:
            raise ValueError(f"top_k must be in [1, n_samples], got {self.cfg.top_k}")
        self.stats: dict[str, float] = {}
        self.reset()

    def reset(self) -> None:
        """Zero mean, initial std, the sampling stream re-seeded (call at episode start)."""
        c, like = self.cfg, self.robot.q_min
        self.limit = (c.speed_fraction * self.robot.qd_max).to(like)  # (n,) rad/s
        self.mean = like.new_zeros(c.horizon, self.robot.n_dof)
        self.std = like.new_full((c.horizon, self.robot.n_dof), c.init_std)
        self.last_plan = self.mean.clone()
        self._gen = torch.Generator(device=like.device).manual_seed(c.seed)

    def _clip(self, u: torch.Tensor) -> torch.Tensor:
        return torch.clamp(u, -self.limit, self.limit)

    def plan(self, state: TensorDictBase) -> torch.Tensor:
        """``iterations`` CEM refits from the current distribution; returns the (H, n) mean."""
        with torch.inference_mode():
            mean, std = self._plan(state)
        with torch.inference_mode(False):  # ordinary tensors outlive the call
            self.mean, self.std = mean.clone(), std.clone()
            self.last_plan = self.mean.clone()
        return self.last_plan

    def _plan(self, state: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        c = self.cfg
        mean, std = self.mean.clone(), self.std.clone()
        H, n = mean.shape
        t0 = time.perf_counter()
        best = float("inf")
        for _ in range(c.iterations):
            eps = torch.randn(c.n_samples, H, n, generator=self._gen, device=mean.device,
                              dtype=mean.dtype)  # fmt: skip
            u = self._clip(mean + std * eps)
            if c.keep_mean:
                u[0] = self._clip(mean)
            rollout = self.model.rollout(state, u)
            J = self.cost(rollout, state)
            if is_latent(self.model):
                J = self.model.rescore(state, u, rollout, J, lambda r: self.cost(r, state))
            if not bool(torch.isfinite(J).all()):
                raise FloatingPointError(
                    f"{int((~torch.isfinite(J)).sum())} CEM samples have non-finite cost; "
                    "check the model"
                )
            m, s, _ = cem_refit(u, J, c.top_k)
            mean = c.momentum * mean + (1 - c.momentum) * m
            std = (c.momentum * std + (1 - c.momentum) * s).clamp_min(c.min_std)
            best = min(best, float(J.min()))
        self.stats = {"plan_ms": (time.perf_counter() - t0) * 1e3, "cost_min": best,
                      "cost_last_mean": float(J.mean())}  # fmt: skip
        return self._clip(mean), std

    def step(self, state: TensorDictBase) -> torch.Tensor:
        """Plan, return the first action held for ``n_execute`` steps (m, n); warm-start.

        The next call starts from the mean shifted by one step (the last step repeated) and
        the initial std, or from zero mean with ``warm_start=False``.
        """
        mu = self.plan(state)
        actions = mu[:1].expand(self.cfg.n_execute, -1).clone()
        c = self.cfg
        if c.warm_start:
            self.mean = torch.cat([mu[1:], mu[-1:]])
        else:
            self.mean = torch.zeros_like(mu)
        self.std = torch.full_like(mu, c.init_std)
        return actions
