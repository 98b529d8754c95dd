"""Hybrid rollouts (F_k + F_l), latent costs, two-fidelity re-scoring and the value term.

:class:`HybridRollout` implements the rollout-model interface of
:mod:`tactic.planners.rollout`: for N candidate sequences it rolls out the analytical
kinematics F_k and the learned latent dynamics F_l together, in one call each. The latent
context is a rolling buffer of the last L encoded observations (and the actions executed
between them), so each control step encodes only the newest observation (:meth:`observe`).

Two-fidelity planning (paper Appendix D2): the draft predictor rolls out all N particles;
the planner computes their costs, then :meth:`HybridRollout.rescore` re-rolls the top-M
(lowest draft cost) with the full predictor and replaces their costs, shifted by the mean
full - draft offset of the re-scored set so that both fidelities share one scale inside the
softmax. A safeguard compares the draft's one-step prediction of the action actually
executed (after the MPPI update and the safety projection) with the next encoded
observation; when ``||z_draft_{t+1} - z_{t+1}|| / ||z_{t+1}|| > tau_draft`` the full model
scores every particle for the next ``T_full`` steps (relative, because the latent scale is
learned).

Variants: ``use_kinematics=False`` is TACTIC-L (latent only: joint quantities come from the
joint-state decoder, there is no end-effector tracking term); ``use_latent=False`` is F_k
alone (TACTIC-K, see :class:`~tactic.planners.rollout.KinematicRollout`).

Costs (:class:`HybridCost`, Appendix E), per step (N, H):
``w_kin c_kin + w_safety (c_active + c_pred) + w_goal c_goal`` and the terminal
``-lambda_V V(z_hat_{t+H}, z_g)`` when a value model is given.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase

from tactic import keys
from tactic.planners.costs import KinematicCost, compression, hinge_sq
from tactic.planners.rollout import (
    R_CONTACT_JN,
    R_DQ,
    R_EE_POS,
    R_EE_ROT,
    R_Q,
    R_QD,
    KinematicRollout,
)

log = logging.getLogger(__name__)

R_LATENT = "latent"  # (N, H, d_z) predicted latents
R_Z_GOAL = "z_goal"  # (N, H, d_z) goal latent, expanded (a view)
R_CONTACT_P = "contact_prob"  # (N, H, N_s) decoded contact probabilities
R_Q_DEC = "q_decoded"  # (N, H, n) joints from the joint-state decoder


@dataclass
class HybridConfig:
    """Hybrid model and latent-cost settings (paper Appendix A, D2, E, F)."""

    use_kinematics: bool = True  # F_k (False: TACTIC-L)
    two_fidelity: bool = True  # draft for all particles, full model for the top-M
    top_m: int = 10  # M
    # tau_draft, threshold on the one-step draft error relative to ||z_{t+1}|| (the latent
    # scale is learned, so an absolute 0.1 would mean different things per model)
    tau_draft: float = 0.1
    t_full: int = 4  # T_full, steps scored by the full model after a large draft error
    contact_prob: float = 0.5  # decoded probability above which a taxel is in contact
    # w_goal, on the per-dimension mean of ||z_hat - z_g||^2; for a world model with a fitted
    # goal_scale, on that mean / (goal_scale sigma_p^2): the units of the kinematic position term
    # (there w_goal = lambda_ee = 10 weighs a latent distance like the same end-effector distance)
    w_goal: float = 10.0
    lambda_v: float = 0.1  # lambda_V, terminal value weight


class HybridRollout:
    """F_k and F_l rolled out together for a batch of action sequences.

    Args:
        robot: kinematics (dtype/device of the planner).
        world: a trained :class:`~tactic.models.WorldModel` (full predictor and decoders).
        draft: optional :class:`~tactic.models.DraftWorldModel` (enables two-fidelity).
        cfg: settings.
        dt, f_min: as for :class:`KinematicRollout`.
    """

    def __init__(
        self,
        robot,
        world,
        draft=None,
        cfg: HybridConfig | None = None,
        dt: float = 0.025,
        f_min: float = 2.0,
    ) -> None:
        self.robot, self.world, self.draft = robot, world.eval(), draft
        if draft is not None:
            draft.eval()
        self.cfg = cfg or HybridConfig()
        self.kinematic = KinematicRollout(robot, dt, f_min)
        self.L = world.context
        self.reset()

    # ------------------------------------------------------------------ context
    def reset(self) -> None:
        """Forget the latent history, the goal latent and the fallback state."""
        self.z_hist: list[torch.Tensor] = []  # up to L latents (d_z,)
        self.a_hist: list[torch.Tensor] = []  # up to L-1 executed actions (7,)
        self.z_goal: torch.Tensor | None = None
        self.full_steps_left = 0
        self._draft_next: torch.Tensor | None = None  # (d_z,) pending draft prediction
        self.fallbacks = 0  # times the draft safeguard triggered in this episode
        self.last_draft_error = float("nan")
        self.timings: dict[str, float] = {}  # ms of the last observe / rollout / rescore

    @torch.no_grad()
    def set_goal(self, goal_obs: TensorDictBase) -> None:
        """Encode the goal observation into z_g."""
        self.z_goal = self.world.encode(goal_obs.unsqueeze(0))[0].to(self.robot.q_min)

    def latest_latent(self) -> torch.Tensor:
        """(d_z,) the latent of the newest observation in the context."""
        if not self.z_hist:
            raise RuntimeError("call observe(obs) before asking for the latest latent")
        return self.z_hist[-1]

    @torch.no_grad()
    def observe(self, obs: TensorDictBase, last_action: torch.Tensor | None = None) -> None:
        """Push the newest observation (and the action that led to it) into the context.

        With a draft model and ``last_action`` (n,) rad/s, the action executed since the
        previous observation, the draft safeguard first compares the draft's one-step
        prediction for that action with the new latent.
        """
        t0 = time.perf_counter()
        z = self.world.encode(obs.unsqueeze(0))[0].to(self.robot.q_min)
        self.timings["encode_ms"] = (time.perf_counter() - t0) * 1e3
        if self.draft is not None and last_action is not None and self.z_hist:
            # the draft's prediction for the executed action from the context it was planned
            # in: the planner's mean before its update (particle 0) is not what ran, and the
            # update and the safety projection can move the executed action far from it
            z_ctx, a_ctx = self.context()
            a = last_action.to(z_ctx).reshape(1, 1, -1)
            self._draft_next = self.draft.rollout(z_ctx, a, a_ctx)[0, 0].to(z)
        if self._draft_next is not None:
            err = float((self._draft_next - z).norm() / z.norm().clamp(min=1e-9))
            self._draft_next = None  # one prediction, one comparison
            self.last_draft_error = err
            if err > self.cfg.tau_draft:
                if self.full_steps_left == 0:
                    self.fallbacks += 1
                    log.debug(
                        "draft error %.3f > %.3f: full model for %d steps",
                        err,
                        self.cfg.tau_draft,
                        self.cfg.t_full,
                    )
                self.full_steps_left = self.cfg.t_full
            elif self.full_steps_left > 0:
                self.full_steps_left -= 1
        if last_action is not None and self.z_hist:
            self.a_hist = (self.a_hist + [last_action.to(z)])[-(self.L - 1) :]
        if not self.z_hist:  # episode start: repeat the first latent, mean actions
            self.z_hist = [z] * self.L
        else:
            self.z_hist = (self.z_hist + [z])[-self.L :]

    def context(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The latent context ``(z (1, L, d_z), a (1, L-1, n) or None)`` the rollouts start from
        (the actions are None until L - 1 have been executed)."""
        if not self.z_hist:
            raise RuntimeError("call observe(obs) before planning")
        z = torch.stack(self.z_hist)[None]  # (1, L, d)
        if len(self.a_hist) < self.L - 1:
            return z, None
        return z, torch.stack(self.a_hist)[None]  # (1, L-1, 7)

    @property
    def using_draft(self) -> bool:
        return self.draft is not None and self.cfg.two_fidelity and self.full_steps_left == 0

    # ------------------------------------------------------------------ rollout
    @torch.no_grad()
    def rollout(self, state: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """Rollout TensorDict (N, H): kinematic entries plus latents and decodings."""
        z_ctx, a_ctx = self.context()
        model = self.draft if self.using_draft else self.world
        t0 = time.perf_counter()
        z_hat = model.rollout(z_ctx, actions.to(z_ctx), a_ctx).to(actions)
        t1 = time.perf_counter()
        out = self._assemble(state, actions, z_hat)
        self.timings.update(
            latent_ms=(t1 - t0) * 1e3,
            kinematic_ms=self._kin_ms,
            decode_ms=(time.perf_counter() - t1) * 1e3 - self._kin_ms,
            full_model_all=float(not self.using_draft),
        )
        return out

    def _assemble(self, state, actions, z_hat) -> TensorDictBase:
        N, H = actions.shape[:2]
        t0 = time.perf_counter()
        if self.cfg.use_kinematics:
            td = self.kinematic.rollout(state, actions)
        else:
            q = self.world.decode_q(z_hat).to(actions)
            q0 = state.get(keys.Q).to(actions)
            dq = torch.diff(q, dim=1, prepend=q0.expand(N, 1, -1))
            idx, normals = self.kinematic.contacts(state)
            ee_pos, ee_rot, jn = self.robot.planning_kinematics(q, idx, normals)
            td = TensorDict(
                {
                    R_Q: q,
                    R_QD: actions,
                    R_DQ: dq,
                    R_EE_POS: ee_pos,
                    R_EE_ROT: ee_rot,
                    R_CONTACT_JN: jn,
                },
                batch_size=[N, H],
            )
        self._kin_ms = (time.perf_counter() - t0) * 1e3
        td.set(R_LATENT, z_hat)
        td.set(R_CONTACT_P, self.world.decode_contacts(z_hat).to(actions))
        td.set(R_Q_DEC, self.world.decode_q(z_hat).to(actions))
        if self.z_goal is not None:
            td.set(R_Z_GOAL, self.z_goal.expand(N, H, -1))
        return td

    @torch.no_grad()
    def rescore(self, state, actions, rollout, J, total_cost) -> torch.Tensor:
        """Two-fidelity: re-roll the top-M draft candidates with the full model.

        The full model's costs are not on the draft's scale: the distilled draft is biased
        (its latents, hence c_goal, c_pred and the value term, sit systematically apart;
        measured, the full costs were lower by a median 58 % of the batch's cost range), and
        raw full costs in one softmax with draft costs gave the M re-scored particles all
        the weight (ESS 7.8 against 23.9 without a latent model). The re-scored costs are
        therefore shifted by the mean offset ``mean_top(J_full - J_draft)`` measured on the
        re-scored set itself. A softmax is invariant to one constant added to every cost, so
        this equals adding the offset to all N particles, i.e. assuming the offset seen on
        the top-M holds for the rest: the full model re-ranks the top-M among themselves,
        and their common shift against the other particles is the draft's. When
        ``J_full = J_draft + const`` the weights are exactly those of the draft alone.

        Args:
            actions: (N, H, n) candidates; rollout: their (draft) rollout; J: (N,) costs.
            total_cost: ``fn(rollout TensorDict) -> (N',)`` the planner's total cost.

        Returns:
            (N,) costs with the top-M replaced by their offset-corrected full-model costs;
            ``timings["rescore_offset"]`` holds the offset removed.
        """
        if not self.using_draft:
            self.timings["rescore_ms"] = 0.0
            return J
        t0 = time.perf_counter()
        m = min(self.cfg.top_m, J.shape[0])
        top = torch.topk(J, m, largest=False).indices
        z_ctx, a_ctx = self.context()
        z_full = self.world.rollout(z_ctx, actions[top].to(z_ctx), a_ctx).to(actions)
        sub = self._assemble(state, actions[top], z_full)
        j_full = total_cost(sub)  # (M,)
        offset = (j_full - J[top]).mean()
        J = J.clone()
        J[top] = j_full - offset
        self.timings["rescore_ms"] = (time.perf_counter() - t0) * 1e3
        self.timings["rescore_offset"] = float(offset)
        return J


class HybridCost:
    """Per-step hybrid cost (N, H): kinematic terms, c_active + c_pred, c_goal.

    Args:
        robot: kinematics. kinematic: the :class:`KinematicCost` (weights, k_spr, F_safe).
        cfg: latent weights. use_ee: keep the end-effector tracking term (False for
            TACTIC-L, whose goal is the latent goal).
        goal_scale: the world model's latent units per m^2 of end-effector distance
            (:mod:`tactic.models.goal_scale`); None keeps c_goal in latent units.
    """

    def __init__(
        self,
        robot,
        kinematic: KinematicCost,
        cfg: HybridConfig | None = None,
        use_ee: bool = True,
        goal_scale: float | None = None,
    ) -> None:
        self.robot, self.kin, self.cfg, self.use_ee = (
            robot,
            kinematic,
            cfg or HybridConfig(),
            use_ee,
        )
        if goal_scale is not None and not goal_scale > 0:
            raise ValueError(f"goal_scale must be positive, got {goal_scale}")
        self.goal_scale = goal_scale

    def terms(self, rollout: TensorDictBase, state: TensorDictBase) -> dict[str, torch.Tensor]:
        out = self.kin.terms(rollout, state)
        if not self.use_ee:
            out.pop("ee_pos", None)
            out.pop("ee_rot", None)
        c = self.kin.cfg
        if R_CONTACT_P in rollout.keys():
            out["pred"] = c.w_safety * predicted_force_cost(
                self.robot,
                rollout.get(R_CONTACT_P),
                rollout.get(R_Q),  # F_k's joints (decoded ones for TACTIC-L)
                rollout.get(R_DQ),
                c.k_spr,
                c.f_safe,
                self.cfg.contact_prob,
                q0=state.get(keys.Q),
                f0=state.get(keys.TACTILE),
                f_min=c.f_min,
                f_max=c.f_max,
            )
        if R_Z_GOAL in rollout.keys():
            out["goal"] = self.goal_term(rollout)
        return out

    def goal_term(self, rollout: TensorDictBase) -> torch.Tensor:
        """``w_goal c_goal`` per step (N, H) from the rollout's latents and goal latent.

        c_goal is the mean over latent dimensions of ``(z_hat - z_g)^2`` (the sum grows with
        d_z); with ``goal_scale`` it is divided by ``goal_scale sigma_p^2``, the units of the
        kinematic position term ``||p - p_g||^2 / sigma_p^2``.
        """
        c_goal = (rollout.get(R_LATENT) - rollout.get(R_Z_GOAL)).square().mean(-1)
        if self.goal_scale is not None:
            c_goal = c_goal / (self.goal_scale * self.kin.cfg.sigma_p**2)
        return self.cfg.w_goal * c_goal

    def __call__(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        return torch.stack(list(self.terms(rollout, state).values())).sum(0)


def contact_onsets(prob: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """First horizon step with decoded contact per taxel: (N, H, K) -> (N, K); H if none."""
    hit = prob > threshold
    H = prob.shape[1]
    steps = torch.arange(H, device=prob.device)[None, :, None].expand_as(hit)
    return torch.where(hit, steps, H).min(dim=1).values


def predicted_force_cost(
    robot,
    prob: torch.Tensor,
    q_roll: torch.Tensor,
    dq: torch.Tensor,
    k_spr: float,
    f_safe: float,
    threshold: float = 0.5,
    q0: torch.Tensor | None = None,
    f0: torch.Tensor | None = None,
    f_min: float = 2.0,
    f_max: float = 100.0,
) -> torch.Tensor:
    """c_pred (N, H): spring forces from each taxel's measured or predicted contact state.

    Appendix E: the onset of each taxel's contact fixes a reference configuration, after
    which the spring model ``delta <- max(0, delta - Jn dq)``, ``F = k_spr delta`` converts
    compression along the contact normal into force; ``[F - F_safe]_+^2`` is averaged over
    all N_s taxels. The state at the onset initialises the spring:

    - a taxel measured in contact at time t (``f0 > f_min``) has its onset at t, reference
      ``q0`` and initial compression ``clip(f0, 0, F_max) / k_spr``, as for c_active (a
      contact already at 30 N is 30 N, not 0 N, at the start of the horizon);
    - any other taxel's onset is the first step with decoded probability above
      ``threshold``; its reference is the rolled-out configuration there (F_k's joints, exact
      for the candidate actions, where the joint-state decoder is off by ~0.2 rad; TACTIC-L
      passes decoded joints as its rollout) and its initial compression ``f_min / k_spr``,
      the least force the decoded contact label (force > f_min) stands for.

    Starting every contact at zero compression at its onset needed 6.6 cm of penetration
    within the 0.2 s horizon to reach 15 N, so the term was almost never non-zero. A taxel
    measured in contact also enters c_active (its mean over the active set); here it counts
    with weight 1/N_s, the paper's sum ``c_active + c_pred``.

    Args:
        prob: (N, H, N_s) decoded contact probabilities of z_hat_{t+1..t+H}.
        q_roll: (N, H, n) rolled-out joints q_hat_{t+1..t+H}, rad (the Jacobians' too).
        dq: (N, H, n) joint increments q_hat_{t+i+1} - q_hat_{t+i}, rad.
        k_spr: N/m. f_safe: N. threshold: decoded probability of contact.
        q0: (n,) measured joints at t; f0: (N_s,) measured forces at t, N (both or neither).
        f_min: contact threshold, N. f_max: largest measured force represented, N.

    Returns:
        (N, H) cost, N^2.
    """
    N, H, K = prob.shape
    onset = contact_onsets(prob, threshold) + 1  # (N, K) in steps of q_full below
    delta0 = prob.new_full((N, K), f_min / k_spr)  # (N, K) m
    if f0 is not None:
        measured = f0.to(prob) > f_min  # (K,)
        onset = torch.where(measured, 0, onset)
        delta0 = torch.where(measured, f0.to(prob).clamp(max=f_max) / k_spr, delta0)
    if bool((onset > H).all()):  # no contact measured or predicted
        return prob.new_zeros(N, H)
    # q_full[:, j] is the configuration j steps after t: q_t (measured), then the rollout
    q_first = q_roll[:, :1] - dq[:, :1] if q0 is None else q0.to(q_roll).expand(N, 1, -1)
    q_full = torch.cat([q_first, q_roll], dim=1)  # (N, H + 1, n)
    n = q_full.shape[-1]
    ref = q_full.gather(1, onset.clamp(max=H)[..., None].expand(N, K, n))  # (N, K, n)
    normals = -robot.taxel_normals_at(ref)  # (N, K, 3): each taxel at its own onset q
    idx = torch.arange(K, device=prob.device)
    _, _, jn = robot.planning_kinematics(q_roll, idx, normals[:, None])  # (N, H, K, n)
    dx = (jn * dq[..., None, :]).sum(-1)  # (N, H, K) normal motion of step i, m
    # step i moves q_full[:, i] -> q_full[:, i + 1]; compression accumulates from the onset
    # on: before it no motion counts (delta stays delta0) and no force is exerted
    steps = torch.arange(H, device=prob.device)[None, :, None]  # (1, H, 1)
    started = onset[:, None, :] <= steps  # (N, H, K)
    delta = compression(delta0, torch.where(started, dx, 0.0))
    return hinge_sq(torch.where(started, k_spr * delta, 0.0), f_safe)


def value_terminal(value_model, lambda_v: float = 0.1):
    """MPPI terminal term ``-lambda_V V(z_hat_{t+H}, z_g)`` over a hybrid rollout, (N,).

    The rollout-level form of :func:`tactic.models.value.value_terminal_cost` (which holds
    the term itself): it reads the last predicted latent and the goal latent of the rollout
    and moves them to the value model's device.

    Args:
        value_model: a trained :class:`~tactic.models.value.GoalConditionedIQL`.
        lambda_v: lambda_V, the term's weight.

    Returns:
        ``terminal(rollout (N, H), state) -> (N,)`` for :class:`~tactic.planners.mppi.MPPI`.
    """
    from tactic.models.value import value_terminal_cost

    cost = value_terminal_cost(value_model, lambda_v)

    def terminal(rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        if R_Z_GOAL not in rollout.keys():
            raise KeyError("the value term needs a goal latent: call HybridRollout.set_goal")
        z_end = rollout.get(R_LATENT)[:, -1]  # (N, d_z)
        z_goal = rollout.get(R_Z_GOAL)[:, -1]
        device = value_model.device
        return cost(z_end.to(device), z_goal.to(device)).to(z_end)

    return terminal
