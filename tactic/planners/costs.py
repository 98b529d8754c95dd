"""Rollout costs (paper Appendix E): pure functions returning per-step costs (N, H).

Each term reads tensors from a rollout TensorDict (see :mod:`tactic.planners.rollout`);
:class:`KinematicCost` composes the kinematic and active-force terms with the paper's
weights. The planner sums per-step costs with the discount ``gamma``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from tactic import keys
from tactic.planners.rollout import R_CONTACT_JN, R_DQ, R_EE_POS, R_EE_ROT, R_Q, R_QD


def joint_limit_cost(q: torch.Tensor, q_min: torch.Tensor, q_max: torch.Tensor) -> torch.Tensor:
    """Soft joint limits ``sum_m [q - (q_max - Dq)]_+^2 + [(q_min + Dq) - q]_+^2``.

    ``Dq = 0.05 (q_max - q_min) / 2`` per joint (the paper's margin).

    Args:
        q: (..., n) joints, rad. q_min, q_max: (n,).

    Returns:
        (...) cost in rad^2.
    """
    return _soft_band_cost(q, *_soft_band(q_min, q_max))


def _soft_band(q_min: torch.Tensor, q_max: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre and half-width of the soft band ``[q_min + Dq, q_max - Dq]``."""
    return 0.5 * (q_max + q_min), 0.475 * (q_max - q_min)  # (q_max - q_min) / 2 - Dq


def _soft_band_cost(q: torch.Tensor, centre: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    # at most one side of the band can be violated, so both hinges are one hinge on the
    # distance from the band's centre
    return ((q - centre).abs() - half).clamp(min=0).square().sum(-1)


def ee_pose_cost(
    pos: torch.Tensor,
    rot: torch.Tensor,
    goal_pos: torch.Tensor,
    goal_rot: torch.Tensor,
    sigma_p: float = 0.1,
    sigma_r: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Position and orientation tracking terms (each (...)).

    ``||p - p_g||^2 / sigma_p^2`` and ``||I - R_g^T R||_F^2 / sigma_R^2``.

    Args:
        pos: (..., 3) m. rot: (..., 3, 3). goal_pos: (3,). goal_rot: (3, 3), a rotation.
    """
    c_pos = (pos - goal_pos).square().sum(-1) / sigma_p**2
    # R_g being a rotation, I - R_g^T R = R_g^T (R_g - R) has the norm of R_g - R: the same
    # value elementwise (for any R), with no batched 3 x 3 products and no cancellation
    # near the goal
    c_rot = (goal_rot - rot).square().sum((-1, -2)) / sigma_r**2
    return c_pos, c_rot


def action_cost(u: torch.Tensor) -> torch.Tensor:
    """``||u||^2`` per step, (...)."""
    return u.square().sum(-1)


def spring_forces(
    contact_jn: torch.Tensor, dq: torch.Tensor, f0: torch.Tensor, k_spr: float, f_max: float
) -> torch.Tensor:
    """Predicted normal forces of active contacts under the linear spring model.

    Compression starts from the measured force, ``delta_t = clip(f, 0, F_max) / k_spr``,
    and accumulates ``delta <- max(0, delta - dx_n)`` with ``dx_n = Jn_hat dq`` (positive
    normal motion is separation); force ``k_spr * delta``.

    The initial compression is clipped as a force (the paper's
    ``clip(f / k_spr, 0, delta_max)`` with ``delta_max = F_max / k_spr``): a compression
    bound chosen apart from the fitted ``k_spr`` can sit below ``F_safe / k_spr`` (0.05 m at
    226.5 N/m is 11.3 N < 15 N), and every contact measured above F_safe was then modelled
    as safe, so holding still against 60 N cost nothing. Bounding the force keeps every
    measured force up to ``F_max`` represented; :class:`KinematicCostConfig` requires
    ``F_max > F_safe``.

    Args:
        contact_jn: (N, H, K, n) normal Jacobian rows along the rollout.
        dq: (N, H, n) joint increments per step.
        f0: (K,) measured forces at time t, N.
        k_spr: spring stiffness, N/m. f_max: largest measured force represented, N.

    Returns:
        (N, H, K) forces in N.
    """
    dx = (contact_jn @ dq[..., :, None])[..., 0]  # (N, H, K)
    delta0 = f0.clamp(0, f_max) / k_spr  # (K,) m
    return k_spr * compression(delta0, dx)


def compression(delta0: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
    """The spring scan ``delta_i = max(0, delta_{i-1} - dx_i)`` over the horizon, (N, H, K) m.

    A reflected random walk: with the unclamped ``c_i = delta_0 - sum_{l<=i} dx_l``,
    ``delta_i = c_i - min(0, min_{l<=i} c_l)``, three tensor ops instead of two per step.

    Args:
        delta0: (K,) or (N, K) initial compressions, m, >= 0.
        dx: (N, H, K) normal motion per step, m (positive: separation).
    """
    c = delta0.unsqueeze(-2) - torch.cumsum(dx, dim=1)  # (N, H, K)
    return c - torch.cummin(c, dim=1).values.clamp(max=0)


def hinge_sq(f: torch.Tensor, f_safe: float) -> torch.Tensor:
    """``[f - F_safe]_+^2`` averaged over the last dimension (0 when it is empty)."""
    if f.shape[-1] == 0:
        return f.new_zeros(f.shape[:-1])
    return (f - f_safe).clamp(min=0).square().mean(-1)


@dataclass
class KinematicCostConfig:
    """Weights of ``c_kin`` and ``c_active`` (Appendix E)."""

    w_lim: float = 1000.0  # lambda_lim
    w_coll: float = 1000.0  # lambda_coll (0 disables the learned self-collision term)
    w_ee_rot: float = 15.0  # lambda_ee, orientation
    w_ee_pos: float = 10.0  # lambda_ee, position
    w_u: float = 1.0  # lambda_u
    w_kin: float = 1.0  # w_kin
    w_safety: float = 1.0  # w_safety
    sigma_p: float = 0.1  # sigma_p, m
    sigma_r: float = 1.0  # sigma_R
    f_safe: float = 15.0  # F_safe, N
    # f_min, N: active contacts, for states without the planner's (keys.PLAN_CONTACT_*): with
    # them the cost follows the planner's contacts, the ones the rollout's rows belong to
    f_min: float = 2.0
    # k_spr, N/m: spring of the force model, fit offline from simulated Maze pushes by
    # `python scripts/fit_spring.py --pushes 48 --seed 0` (checkpoints/k_spr_maze.json)
    k_spr: float = 226.5
    # F_max = k_spr * delta_max, N: the initial compression is clipped as a force, so any
    # measured force up to F_max is represented (a 0.05 m bound at this k_spr was 11.3 N,
    # below F_safe); it only guards against single-taxel spikes and must exceed F_safe
    f_max: float = 100.0
    # x1000 (App. E, "Weights and implementation"): a step whose rollout leaves the hard joint
    # limits or is predicted in self-collision has its c_lim / c_coll term multiplied by this
    # factor instead of being rejected; 1 disables it
    infeasible_factor: float = 1000.0
    # c_coll above which a step counts as a self-collision: the shipped hinge is
    # relu(0.02 m - d_hat), so 0.02 means a predicted signed distance d_hat < 0
    coll_infeasible: float = 0.02
    gamma: float = 0.98  # discount over the horizon

    def __post_init__(self) -> None:
        if not self.f_max > self.f_safe:
            raise ValueError(
                f"f_max ({self.f_max} N) must exceed f_safe ({self.f_safe} N): measured forces "
                "above F_safe would otherwise be modelled as safe"
            )
        if self.infeasible_factor < 1:
            raise ValueError(f"infeasible_factor must be >= 1, got {self.infeasible_factor}")


class KinematicCost:
    """``w_kin c_kin + w_safety c_active`` per rollout step, (N, H).

    Infeasible steps (paper App. E): where a rolled-out configuration is outside the hard
    joint limits ``[q_min, q_max]``, that step's ``c_lim`` is multiplied by
    ``cfg.infeasible_factor`` (1000); where the self-collision cost exceeds
    ``cfg.coll_infeasible`` (predicted contact between links), its ``c_coll`` is. The soft
    terms alone are too small (a joint at its hard limit costs ``lambda_lim Dq^2`` = 12-18) to
    change the ranking against the tracking terms; the factor makes an infeasible sample
    lose its weight without rejecting it.

    Args:
        robot: provides joint limits.
        cfg: weights.
        self_collision: optional callable ``q (..., n) -> cost (...)`` (the learned
            classifier of :mod:`tactic.planners.collision`).
    """

    def __init__(self, robot, cfg: KinematicCostConfig | None = None, self_collision=None):
        self.robot = robot
        self.cfg = cfg or KinematicCostConfig()
        self.self_collision = self_collision
        self._band = _soft_band(robot.q_min, robot.q_max)

    def terms(self, rollout: TensorDictBase, state: TensorDictBase) -> dict[str, torch.Tensor]:
        """Every weighted term, each (N, H)."""
        c = self.cfg
        wk = c.w_kin  # folded into the scalar weights of the c_kin terms
        q = rollout.get(R_Q)
        centre, half = (t.to(q) for t in self._band)
        c_lim = _soft_band_cost(q, centre, half)  # (N, H) rad^2
        if c.infeasible_factor != 1:
            lo, hi = self.robot.q_min.to(q), self.robot.q_max.to(q)
            outside = ((q < lo) | (q > hi)).any(-1)  # (N, H): beyond the hard limits
            c_lim = torch.where(outside, c.infeasible_factor * c_lim, c_lim)
        out = {"lim": (wk * c.w_lim) * c_lim}
        if self.self_collision is not None and c.w_coll:
            c_coll = self.self_collision(q)  # (N, H)
            if c.infeasible_factor != 1:
                hit = c_coll > c.coll_infeasible
                c_coll = torch.where(hit, c.infeasible_factor * c_coll, c_coll)
            out["coll"] = (wk * c.w_coll) * c_coll
        goal_pos = state.get(keys.GOAL_POS, None)
        if goal_pos is not None:
            gr = goal_rotation(state.get(keys.GOAL_QUAT), q)
            c_pos, c_rot = ee_pose_cost(
                rollout.get(R_EE_POS),
                rollout.get(R_EE_ROT),
                goal_pos.to(q),
                gr,
                c.sigma_p,
                c.sigma_r,
            )
            out["ee_pos"] = (wk * c.w_ee_pos) * c_pos
            out["ee_rot"] = (wk * c.w_ee_rot) * c_rot
        out["u"] = (wk * c.w_u) * action_cost(rollout.get(R_QD))
        jn = rollout.get(R_CONTACT_JN)
        if jn.shape[-2] > 0:
            f0 = state.get(keys.PLAN_CONTACT_FORCE, None)  # the planner's active forces
            if f0 is None or f0.shape[0] != jn.shape[-2]:
                f = state.get(keys.TACTILE).to(q)
                f0 = f[f > c.f_min]
            forces = spring_forces(jn, rollout.get(R_DQ), f0.to(q), c.k_spr, c.f_max)
            out["active"] = c.w_safety * hinge_sq(forces, c.f_safe)
        return out

    def __call__(self, rollout: TensorDictBase, state: TensorDictBase) -> torch.Tensor:
        terms = self.terms(rollout, state)
        return torch.stack(list(terms.values())).sum(0)


def goal_rotation(quat: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Goal rotation (3, 3) from a (4,) quaternion (w, x, y, z), in ``like``'s dtype/device.

    A single quaternion is turned into a matrix on the host (a 20-op tensor program for nine
    numbers otherwise); batched quaternions (..., 4) use :func:`quat_to_matrix`.

    The quaternion is normalised first, so the goal is an exact rotation, which
    :func:`ee_pose_cost` relies on (a float32 quaternion is unit only to about 1e-7).
    """
    if quat.ndim != 1:
        return quat_to_matrix(torch.nn.functional.normalize(quat.to(like), dim=-1))
    w, x, y, z = quat.tolist()
    norm = math.sqrt(w * w + x * x + y * y + z * z)  # a unit quaternion: an exact rotation
    if not norm > 1e-12:
        raise ValueError(f"the goal quaternion must be non-zero and finite, got {quat.tolist()}")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return torch.tensor(rows, dtype=like.dtype, device=like.device)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    w, x, y, z = q.unbind(-1)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def discounted_sum(cost: torch.Tensor, gamma: float) -> torch.Tensor:
    """``sum_i gamma^i cost[..., i]`` over the horizon: (N, H) -> (N,)."""
    h = cost.shape[-1]
    g = gamma ** torch.arange(h, dtype=cost.dtype, device=cost.device)
    return cost @ g
