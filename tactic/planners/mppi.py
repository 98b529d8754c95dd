"""Contact-aware MPPI over joint velocities (paper Sec. "Contact-Aware Action Sampling").

One planning step, all batched over the N particles and H horizon steps:

1. smooth perturbations: STORM-style Halton + B-spline acceleration noise with the current
   covariance, integrated to joint velocities (:mod:`tactic.planners.sampling`);
2. contact-aware shaping and the safety QP from the measured taxel forces and the contact
   normal Jacobian at the current configuration (:mod:`tactic.planners.shaping`);
3. candidate actions ``u = clip(mu + delta, -qd_max, qd_max)``; special particles: row 0 is
   the mean itself, row 1 the previous step's best sequence shifted by one step;
4. one rollout-model call, per-step costs (N, H), discounted sum ``J`` (N,) plus an optional
   terminal term and the cross-replan smoothing term on the first action; a latent model
   (``rescore``, two-fidelity) then re-scores its top-M;
5. weights ``softmax(-(J - min J) / beta)``; mean and covariance moved toward the weighted
   sample moments with their own step sizes; covariance floor ``kappa``;
6. return the first action of the updated mean; the mean is shifted by one step for the
   next call (warm start).

The state (mean, covariance, previous best) lives in :class:`MPPI`; the math is in pure
functions (:func:`mppi_weights`, :func:`update_mean`, :func:`update_covariance`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.bench.timing import timed
from tactic.planners.costs import discounted_sum
from tactic.planners.interfaces import RolloutModel, is_latent
from tactic.planners.rollout import R_QD
from tactic.planners.sampling import HaltonSplineNoise, NoiseConfig
from tactic.planners.shaping import SafetyQP, ShapingConfig, host64, shaping_matrix_host


@dataclass
class MPPIConfig:
    """MPPI hyper-parameters; the first block is the paper's table (Appendix A)."""

    horizon: int = 8  # H
    dt: float = 0.025  # Delta t, s
    n_particles: int = 100  # N
    temperature: float = 0.05  # beta, of softmax(-J / beta) after normalising J to [0, 1]
    normalize_costs: bool = True  # divide J - min J by its range before the softmax
    step_size_mean: float = 0.9  # alpha_mu (STORM: 0.98)
    step_size_cov: float = 0.5  # alpha_Sigma (STORM: 0.7)
    init_std: float = 4.0  # rad/s^2, initial acceleration-noise std per joint
    kappa: float = 0.05  # (rad/s^2)^2, covariance floor added at each update
    full_covariance: bool = True  # adapt the full n x n covariance (else its diagonal)
    gamma: float = 0.98  # discount over the horizon
    n_execute: int = 1  # m: actions executed before replanning
    special_particles: bool = True  # keep the mean and the shifted previous best
    project_executed: bool = True  # the executed action also satisfies the safety QP
    # lambda_acc, (rad/s^2)^-2: cross-replan smoothing, ``lambda_acc ||(u_0 - u_prev) / dt||^2``
    # on each particle's first action against the previous executed one (not in the paper;
    # nothing else ties consecutive plans together); 0 disables it
    w_smooth: float = 0.3
    # N, hysteresis of the contact sets between planning steps (not in the paper; 0: off): a
    # contact active at the previous step stays active down to f_min - h, and one in the
    # safety QP stays there down to F_safe - h, so a force hovering at a threshold does not
    # switch the shaping, the spring cost and the QP on and off from step to step. Measured on
    # the redesigned Maze (1 N, 30 seeds): no change of jerk, SR or FV, so it is off
    contact_hysteresis: float = 0.0
    # rad/s^2, limit on the executed command's change between control steps (not in the
    # paper; 0: off): |u_t - u_{t-1}| <= accel_limit * dt per joint, applied before the
    # safety projection of the executed action (the cone wins where they conflict). Measured
    # on the redesigned Maze (10 rad/s^2, 30 seeds): it rarely binds, no change of jerk; off
    accel_limit: float = 0.0
    seed: int = 0  # Halton scrambling
    fixed_samples: bool = True  # STORM: reuse one set of unit noise at every step
    shaping: ShapingConfig = field(default_factory=ShapingConfig)


def mppi_weights(costs: torch.Tensor, temperature: float, normalize: bool = True) -> torch.Tensor:
    """Stable MPPI weights ``softmax(-(J - min J) / beta)`` over particles, (N,) -> (N,).

    With ``normalize`` the shifted costs are divided by their range first, so ``beta`` is
    relative to the spread of this batch (robust to cost scale).
    """
    shifted = costs - costs.min()
    if normalize:
        shifted = shifted / shifted.max().clamp(min=1e-9)
    return torch.softmax(-shifted / temperature, dim=0)


def update_mean(mu: torch.Tensor, u: torch.Tensor, w: torch.Tensor, step: float) -> torch.Tensor:
    """``(1 - a) mu + a sum_j w_j u_j``; mu (H, n), u (N, H, n), w (N,)."""
    mean = (w @ u.reshape(u.shape[0], -1)).view(u.shape[1:])  # one GEMV
    return (1 - step) * mu + step * mean


def update_covariance(
    cov: torch.Tensor, eta: torch.Tensor, w: torch.Tensor, step: float, kappa: float, full: bool
) -> torch.Tensor:
    """Move the acceleration-noise covariance toward the weighted second moment.

    Args:
        cov: (n, n) current covariance, (rad/s^2)^2.
        eta: (N, H, n) acceleration perturbations of the particles (around the mean).
        w: (N,) MPPI weights.
        full: keep off-diagonal terms; else only the diagonal.

    Returns:
        (n, n) ``(1 - a) cov + a sum_j w_j mean_i eta eta^T + kappa I``.
    """
    n = eta.shape[-1]
    flat = eta.reshape(-1, n)  # (N H, n): one GEMM
    moment = (eta * w[:, None, None]).reshape(-1, n).mT @ flat / eta.shape[1]
    if not full:
        moment = torch.diag(torch.diagonal(moment))
    out = (1 - step) * cov + step * moment
    out.diagonal().add_(kappa)  # + kappa I, on the fresh tensor
    return out


class _Contacts(NamedTuple):
    """The active contacts of one control step on the host, float64."""

    idx: np.ndarray  # (K,) taxel indices, force > f_min
    forces: np.ndarray  # (K,) N
    jn: np.ndarray  # (K, n) normal Jacobian rows at q_t


def _validate(name: str, t: torch.Tensor) -> None:
    if not bool(torch.isfinite(t).all()):
        raise ValueError(f"planner input {name} contains NaN or inf: {t}")


class MPPI:
    """Receding-horizon contact-aware MPPI with warm start.

    Args:
        robot: kinematics (joint-velocity limits, contact normal Jacobians).
        model: a :class:`~tactic.planners.interfaces.RolloutModel`, ``model.rollout(state,
            actions (N, H, n)) -> TensorDict (N, H)``; a
            :class:`~tactic.planners.interfaces.LatentRolloutModel` also re-scores its
            candidates (``rescore``, two-fidelity planning).
        cost: ``cost(rollout, state) -> (N, H)`` per-step costs.
        cfg: hyper-parameters.
        terminal: optional ``terminal(rollout, state) -> (N,)`` cost added to ``J`` (e.g.
            the IQL value term).

    Examples:
        >>> from tactic.robots import load_robot
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tactic import keys
        >>> from tactic.planners import MPPI, KinematicCost, KinematicRollout
        >>> robot = load_robot("kinova3").float()
        >>> mppi = MPPI(robot, KinematicRollout(robot), KinematicCost(robot))
        >>> state = TensorDict({keys.Q: torch.zeros(7), keys.TACTILE: torch.zeros(22)}, [])
        >>> mppi.step(state).shape  # the first action, (n_execute, n) rad/s
        torch.Size([1, 7])
    """

    def __init__(
        self,
        robot,
        model: RolloutModel,
        cost: Callable[[TensorDictBase, TensorDictBase], torch.Tensor],
        cfg: MPPIConfig | None = None,
        terminal: Callable[[TensorDictBase, TensorDictBase], torch.Tensor] | None = None,
    ) -> None:
        self.cfg = cfg = cfg or MPPIConfig()
        self.robot, self.model, self.cost, self.terminal = robot, model, cost, terminal
        self.noise = HaltonSplineNoise(
            NoiseConfig(
                n_particles=cfg.n_particles,
                horizon=cfg.horizon,
                n_dof=robot.n_dof,
                dt=cfg.dt,
                seed=cfg.seed,
                fixed_samples=cfg.fixed_samples,
            )
        )
        self.qd_max = robot.qd_max
        self._qd_lo = -robot.qd_max
        self.stats: dict[str, float] = {}
        self.reset()

    def reset(self) -> None:
        """Zero mean, initial covariance, no previous best (call at episode start)."""
        c, like = self.cfg, self.robot.q_min
        self.mu = like.new_zeros(c.horizon, self.robot.n_dof)  # (H, n) rad/s
        self.cov = torch.eye(self.robot.n_dof, dtype=like.dtype, device=like.device) * c.init_std**2
        self.best: torch.Tensor | None = None  # (H, n)
        self.u_prev: torch.Tensor | None = None  # (n,) last executed action, rad/s
        self._qp: SafetyQP | None = None  # safety QP of the last sample's violating contacts
        # taxel indices active / in the QP at the last planning step (contact_hysteresis)
        self._prev_active = np.zeros(0, dtype=np.int64)
        self._prev_viol = np.zeros(0, dtype=np.int64)
        self._last_viol = np.zeros(0, dtype=np.int64)
        self.noise.reset()

    def shift(self, steps: int = 1) -> None:
        """Warm start: drop the first ``steps`` actions, repeat the last one."""
        self.mu = torch.cat([self.mu[steps:], self.mu[-1:].expand(steps, -1)])
        if self.best is not None:
            self.best = torch.cat([self.best[steps:], self.best[-1:].expand(steps, -1)])

    def sample(self, state: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """Candidate action sequences (N, H, n) for ``state`` and shaping info.

        Order: noise -> contact shaping -> special particles -> velocity limits -> safety
        QP, so every particle, the special ones included, satisfies the safety cone of the
        contacts above F_safe (the QP's solution is then clipped to the limits again, which
        keeps it inside the cone for all but the clipped components).
        """
        return self._sample(*self._prepare(state))

    def _sample(
        self, state: TensorDictBase, contacts: _Contacts | None
    ) -> tuple[torch.Tensor, dict]:
        """:meth:`sample` for a prepared state and its host-side contacts.

        The shaping matrix S acts on every perturbation and the noise is linear in its
        covariance factor, so ``S delta(L) = delta(S L)``: S is folded into the factor on the
        host and the batch is drawn once, already shaped.
        """
        c, sh = self.cfg, self.cfg.shaping
        try:
            L = np.linalg.cholesky(host64(self.cov))
        except np.linalg.LinAlgError as err:
            msg = f"MPPI covariance is not positive definite: {self.cov}"
            raise torch.linalg.LinAlgError(msg) from err
        info: dict = {}
        if sh.use_shaping and contacts is not None:
            L = shaping_matrix_host(contacts.jn, contacts.forces, sh) @ L
            info["n_active"] = len(contacts.idx)
        elif sh.use_shaping:
            # no contact: G_force = 0, G_null = I, so S = sigma_null_eff I
            L = (sh.sigma_null**2 + sh.sigma_min**2) ** 0.5 * L
        delta = self.noise.sample(torch.from_numpy(L).to(self.mu))  # (N, H, n) rad/s, shaped
        u = self.mu + delta
        if c.special_particles:
            u[0] = self.mu
            if self.best is not None and c.n_particles > 1:
                u[1] = self.best
        u = self._clip(u)
        self._qp = None
        self._last_viol = np.zeros(0, dtype=np.int64)
        if sh.use_qp and contacts is not None:
            viol = contacts.forces >= sh.f_safe
            h = c.contact_hysteresis
            if h > 0 and len(self._prev_viol):
                held = np.isin(contacts.idx, self._prev_viol) & (contacts.forces >= sh.f_safe - h)
                viol = viol | held
            self._last_viol = contacts.idx[viol]
            if viol.any():
                rows = contacts.jn[viol]
                A = torch.from_numpy(rows).to(self.mu)
                self._qp = SafetyQP(A, max_enum=sh.qp_max_enum, check=False, host_rows=rows)
                u, modified = self._project(u)
                info.update(n_violating=int(viol.sum()), qp_modified=int(modified.sum()))
        return u, info

    def prepare(self, state: TensorDictBase) -> TensorDictBase:
        """Validate ``state`` and add the kinematics of its active contacts at q_t.

        The indices, forces, contact normals and normal Jacobian rows of the taxels above
        ``f_min`` at the current configuration are computed once per step and written to a
        shallow copy of ``state`` under :data:`tactic.keys.PLAN`: shaping, the QP and the
        rollout model's frozen normals all read them. One configuration's kinematics is a
        few 3 x 3 products, so it runs in float64 NumPy on the host (one small copy of q and
        the forces, also for CUDA states). ``state`` itself is not modified; without an
        active contact it is returned as it is.
        """
        return self._prepare(state)[0]

    def _prepare(self, state: TensorDictBase) -> tuple[TensorDictBase, _Contacts | None]:
        q, forces = state.get(keys.Q), state.get(keys.TACTILE)
        qn, fn = host64(q), host64(forces)
        if not (np.isfinite(qn).all() and np.isfinite(fn).all()):
            _validate("q", q)
            _validate("forces", forces)
        idx = state.get(keys.PLAN_CONTACT_IDX, None)
        if idx is not None:  # prepared already
            idx = idx.cpu().numpy()
            f = state.get(keys.PLAN_CONTACT_FORCE, None)
            f = fn[idx] if f is None else host64(f)
            return state, _Contacts(idx, f, host64(state.get(keys.PLAN_CONTACT_JN)))
        on = fn > self.cfg.shaping.f_min
        h = self.cfg.contact_hysteresis
        if h > 0 and len(self._prev_active):  # still active above f_min - h
            held = np.zeros_like(on)
            held[self._prev_active] = True
            on |= held & (fn > self.cfg.shaping.f_min - h)
        active = np.flatnonzero(on)
        if active.size == 0:
            return state, None
        normals, jn = self.robot.contact_rows_numpy(qn, active)  # (K, 3), (K, n)
        like = self.mu
        out = state.copy()
        out.set(keys.PLAN_CONTACT_IDX, torch.from_numpy(active).to(like.device))
        out.set(keys.PLAN_CONTACT_FORCE, torch.from_numpy(fn[active]).to(like))
        out.set(keys.PLAN_CONTACT_NORMAL, torch.from_numpy(normals).to(like))
        out.set(keys.PLAN_CONTACT_JN, torch.from_numpy(jn).to(like))
        return out, _Contacts(active, fn[active], jn)

    def total_cost(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        """Discounted per-step cost, the terminal term and the smoothing term, (N,)."""
        J = discounted_sum(self.cost(rollout, state), self.cfg.gamma)
        if self.terminal is not None:
            J = J + self.terminal(rollout, state)
        if self.cfg.w_smooth:
            J = J + self.smoothing_cost(rollout.get(R_QD)[:, 0], state)
        return J

    def smoothing_cost(self, u0: torch.Tensor, state: TensorDictBase) -> torch.Tensor:
        """Cross-replan smoothing ``lambda_acc ||(u_0 - u_prev) / dt||^2``, (N,).

        Each plan is built from noise around a warm-started mean, and nothing in the
        per-step costs sees the action executed before it, so the executed command jumped
        between replans (jerk 54 rad/s^3 on the Maze against 5.4 for a P-controller). The
        term charges the acceleration from the previous executed action ``u_prev`` (the
        measured joint velocity ``state[keys.QD]`` before the first step) to each
        particle's first action.

        Args:
            u0: (N, n) first actions, rad/s.

        Returns:
            (N,) cost; (rad/s^2)^2 times ``w_smooth``.
        """
        prev = self.u_prev if self.u_prev is not None else state.get(keys.QD, None)
        if prev is None:  # a state without velocities: the arm is taken to be at rest
            prev = torch.zeros_like(u0[0])
        acc = (u0 - prev.to(u0)) / self.cfg.dt  # (N, n) rad/s^2
        return self.cfg.w_smooth * acc.square().sum(-1)

    def plan(self, state: TensorDictBase) -> torch.Tensor:
        """One MPPI iteration from ``state``; returns the (H, n) updated mean sequence.

        Call :meth:`step` for the receding-horizon use (plan, take the first action, shift).
        The iteration runs under ``torch.inference_mode`` (no autograd bookkeeping: a step
        at N = 100, H = 8 took 11-14 % less time than under ``no_grad``); the planner's state
        (mean, covariance, best sequence) is stored as ordinary tensors, so callers may use
        and modify it freely.
        """
        with torch.inference_mode():
            return self._plan(state)

    def _plan(self, state: TensorDictBase) -> torch.Tensor:
        c, stats = self.cfg, {}
        qp_before = self._qp
        with timed(stats, "sample"):
            state, contacts = self._prepare(state)
            u, info = self._sample(state, contacts)
            # the contact sets the hysteresis compares against at the next step
            self._prev_active = contacts.idx if contacts is not None else self._prev_active[:0]
            self._prev_viol = self._last_viol
        with timed(stats, "rollout"):
            rollout = self.model.rollout(state, u)
        with timed(stats, "cost"):
            J = self.total_cost(rollout, state)
            if is_latent(self.model):  # e.g. two-fidelity: the top-M again
                J = self.model.rescore(state, u, rollout, J, lambda r: self.total_cost(r, state))
        with timed(stats, "update"):
            w = mppi_weights(J, c.temperature, c.normalize_costs)
            mu = update_mean(self.mu, u, w, c.step_size_mean)
            # acceleration perturbations of the particles around the old mean
            d = u - self.mu
            eta = torch.diff(d, dim=1, prepend=torch.zeros_like(d[:, :1])) / c.dt
            cov = update_covariance(self.cov, eta, w, c.step_size_cov, c.kappa, c.full_covariance)
            best = torch.argmin(J)
            # one host sync for the finiteness check and the statistics; the state is only
            # updated once the costs are known to be finite
            n_bad, j_min, j_mean, w_sq = torch.stack(
                [(~torch.isfinite(J)).sum().to(J), J.min(), J.mean(), w.square().sum()]
            ).tolist()
            if n_bad:
                self._qp = qp_before  # leave the planner as it was
                raise FloatingPointError(
                    f"{int(n_bad)} rollouts have non-finite cost; check the model"
                )
            with torch.inference_mode(False):  # ordinary tensors outlive the iteration
                self.mu, self.cov, self.best = mu.clone(), cov.clone(), u[best].clone()
        self.stats = {**stats, "cost_min": j_min, "cost_mean": j_mean, "ess": 1.0 / w_sq, **info}
        return self.mu

    def _clip(self, u: torch.Tensor) -> torch.Tensor:
        return torch.clamp(u, self._qd_lo, self.qd_max)

    def _project(self, u: torch.Tensor):
        """Safety QP on actions ``u``, then back inside the velocity limits by uniform scaling.

        The cone ``A u >= 0`` is closed under positive scaling, so shrinking a projected
        action until it fits the (symmetric) velocity box keeps it in the cone; clipping
        per joint would not. Returns actions and the (...) modified mask.
        """
        x, modified = self._qp.project(u)
        scale = (self.qd_max / x.abs().clamp_(min=1e-12)).amin(-1, keepdim=True).clamp_(max=1.0)
        return x * scale, modified

    def step(self, state: TensorDictBase) -> torch.Tensor:
        """Plan, return the first ``n_execute`` actions (m, n), warm-start for next call.

        With ``project_executed`` the executed actions are projected onto the safety cone
        too: the step-size update keeps ``(1 - alpha)`` of the old mean, which was built for
        the previous contacts and may push into a contact that is now above F_safe.
        """
        mu = self.plan(state)
        m = self.cfg.n_execute
        actions = self._clip(mu[:m]).clone()
        if self.cfg.accel_limit > 0:
            prev = self.u_prev if self.u_prev is not None else state.get(keys.QD, None)
            if prev is not None:
                step = self.cfg.accel_limit * self.cfg.dt  # rad/s per control step
                prev = prev.to(actions)
                for i in range(m):  # each executed action against the one before it
                    actions[i] = prev + (actions[i] - prev).clamp(-step, step)
                    prev = actions[i]
        if self.cfg.project_executed and self._qp is not None:
            actions, _ = self._project(actions)
        self.shift(m)
        with torch.inference_mode(False):
            self.u_prev = actions[-1].clone()
        return actions
