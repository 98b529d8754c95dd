"""Contact-aware shaping of MPPI perturbations and the safety projection QP.

Implements Sec. "Contact-Aware Action Sampling" and Appendix C of the paper:

1. active contacts ``C_t = {k : f_k > f_min}``, weights ``rho_k = sat(f_k / F_sat)``;
2. weighted normal Jacobian ``Jt = diag(sqrt(rho)) Jn`` and the contact-normal filter
   ``G_force = Jt^T (Jt Jt^T + eps I)^-1 Jt``, ``G_null = I - G_force``;
3. shaping ``S = sigma_force_eff G_force + sigma_null_eff G_null`` applied to every perturbation;
4. for contacts with ``f_k >= F_safe``: per rollout and step,
   ``argmin_y ||y - d||^2  s.t.  J_viol (mu + y) >= 0``  (rows oriented so ``Jn u > 0`` separates),
   solved by enumerating all ``2^K`` active sets in one batched tensor program.

All functions are pure, batched over leading dimensions, and follow their inputs' device and
dtype. Inputs containing NaN or inf raise ``ValueError`` (this costs one host sync per check).

Examples:
    >>> Jn = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> G_force, G_null = contact_projectors(Jn, torch.ones(2), eps=1e-12)
    >>> S = shaping_matrix(G_force, G_null)
    >>> y, modified = safety_projection(torch.tensor([[-1.0, 0.5, 2.0]]), torch.zeros(3), Jn)
    >>> y.tolist(), modified.tolist()
    ([[0.0, 0.5, 2.0]], [True])
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

__all__ = [
    "SafetyQP",
    "ShapedPerturbations",
    "ShapingConfig",
    "apply_shaping",
    "contact_projectors",
    "force_weights",
    "safety_projection",
    "shape_perturbations",
    "shaping_matrix",
    "subset_masks",
]

logger = logging.getLogger(__name__)

_QP_CHUNK = 1 << 22  # max elements of a (samples, subsets, n + K) block in the enumeration


@dataclass
class ShapingConfig:
    """Contact-aware sampling hyper-parameters (Appendix C, Table "contact-conditioned shaping").

    The paper gives no values for ``F_sat`` or ``F_safe``. ``f_sat = 10 N`` (5x the 2 N detection
    threshold) gives a firm contact full weight while a light brush near ``f_min`` keeps ~0.2.
    ``f_safe`` is the task's safe-force limit (the force costs use the same symbol); 15 N is a
    placeholder above ``f_sat``, so the hard constraint only acts on contacts that already
    press harder than full-weight shaping accounts for. Set it to the task's limit.
    """

    sigma_force: float = 1.0  # sigma_force, std scale in the contact-normal subspace
    sigma_null: float = 0.7  # sigma_null, std scale in the contact nullspace
    sigma_min: float = 0.1  # sigma_min, floor of both effective scales
    eps: float = 1e-4  # epsilon, ridge of the projector's K x K inverse
    f_min: float = 2.0  # f_min, Newtons, active-contact threshold (f > f_min)
    f_sat: float = 10.0  # F_sat, Newtons, force at which a contact weight saturates (chosen)
    f_safe: float = 15.0  # F_safe, Newtons, contacts at or above it enter the QP (chosen)
    qp_max_enum: int = 8  # largest |C_viol| solved by 2^K enumeration; above: cvxpy QP
    use_shaping: bool = True  # contact-conditioned shaping (False with use_qp=False: NoCaSa)
    use_qp: bool = True  # safety projection (False: "contact-aware" without QP ablation)


class ShapedPerturbations(NamedTuple):
    """Output of :func:`shape_perturbations`."""

    delta: Tensor  # (N, H, n) final perturbations
    modified: Tensor  # (N, H) bool, samples changed by the safety projection
    active: Tensor  # (K_all,) bool, active contacts (f > f_min)
    violating: Tensor  # (K_all,) bool, contacts in the QP (active and f >= F_safe)


def _check_finite(**tensors: Tensor) -> None:
    ok = None
    for t in tensors.values():  # one host sync for all of them
        t_ok = torch.isfinite(t).all()
        ok = t_ok if ok is None else ok & t_ok
    if ok is not None and not bool(ok):
        bad = [n for n, t in tensors.items() if not bool(torch.isfinite(t).all())]
        raise ValueError(f"{', '.join(bad)} contains NaN or inf values")


def force_weights(f: Tensor, f_sat: float, check: bool = True) -> Tensor:
    """Contact weights ``rho = clamp(f / F_sat, 0, 1)``.

    Args:
        f: (..., K) taxel normal force magnitudes in Newtons.
        f_sat: saturation force ``F_sat`` in Newtons, > 0.

    Returns:
        (..., K) weights in [0, 1].
    """
    if not f_sat > 0:
        raise ValueError(f"f_sat must be positive, got {f_sat}")
    if check:
        _check_finite(forces=f)
    return (f / f_sat).clamp(0.0, 1.0)


def contact_projectors(
    Jn: Tensor, rho: Tensor, eps: float = 1e-4, mask: Tensor | None = None, check: bool = True
) -> tuple[Tensor, Tensor]:
    """Contact-normal filter ``G_force`` and its complement ``G_null = I - G_force``.

    ``Jt = diag(sqrt(rho)) Jn`` and ``G_force = Jt^T (Jt Jt^T + eps I)^-1 Jt`` via a Cholesky
    solve. Rows with ``mask == False`` (or ``rho == 0``) become zero rows of ``Jt`` and so
    contribute nothing, exactly as if they were dropped; this lets a batch mix contact counts.
    With no rows (K = 0) or no active row, ``G_force = 0`` and ``G_null = I``.

    Args:
        Jn: (..., K, n) normal Jacobian rows ``n_k^T J_k``.
        rho: (..., K) contact weights (broadcastable against ``Jn``'s leading dims).
        eps: ridge ``epsilon`` > 0.
        mask: optional (..., K) bool, active rows.

    Returns:
        G_force, G_null: each (..., n, n), symmetric.
    """
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps}")
    if check:
        _check_finite(Jn=Jn, rho=rho)
    k, n = Jn.shape[-2], Jn.shape[-1]
    w = rho.to(Jn).clamp_min(0.0).sqrt()  # (..., K)
    if mask is not None:
        if mask.dtype != torch.bool:
            raise ValueError(f"mask must be a bool tensor, got {mask.dtype}")
        w = w * mask
    eye_n = torch.eye(n, dtype=Jn.dtype, device=Jn.device)
    if k == 0:
        batch = torch.broadcast_shapes(Jn.shape[:-2], w.shape[:-1])
        g_force = Jn.new_zeros(*batch, n, n)
        return g_force, eye_n.expand(*batch, n, n).clone()
    jt = w[..., None] * Jn  # (..., K, n)
    gram = jt @ jt.mT + eps * torch.eye(k, dtype=Jn.dtype, device=Jn.device)  # (..., K, K)
    chol, info = torch.linalg.cholesky_ex(gram)
    if bool((info != 0).any()):
        raise ValueError(f"Cholesky of Jt Jt^T + eps I failed (eps={eps} too small for {Jn.dtype})")
    g_force = jt.mT @ torch.cholesky_solve(jt, chol)  # (..., n, n)
    g_force = 0.5 * (g_force + g_force.mT)
    return g_force, eye_n - g_force


def shaping_matrix(
    G_force: Tensor,
    G_null: Tensor,
    sigma_force: float = 1.0,
    sigma_null: float = 0.7,
    sigma_min: float = 0.1,
) -> Tensor:
    """Shaping matrix ``S = sigma_force_eff G_force + sigma_null_eff G_null``.

    ``sigma_eff = sqrt(sigma^2 + sigma_min^2)`` for both subspaces.

    Args:
        G_force, G_null: (..., n, n) from :func:`contact_projectors`.

    Returns:
        S: (..., n, n).
    """
    sf = math.sqrt(sigma_force**2 + sigma_min**2)
    sn = math.sqrt(sigma_null**2 + sigma_min**2)
    return sf * G_force + sn * G_null


def apply_shaping(S: Tensor, delta: Tensor, check: bool = True) -> Tensor:
    """Shape every perturbation, ``delta_shaped[..., j, i, :] = S @ delta[..., j, i, :]``.

    Args:
        S: (*B, n, n) shaping matrix.
        delta: (*B, N, H, n) perturbations.

    Returns:
        (*B, N, H, n) shaped perturbations.
    """
    if check:
        _check_finite(perturbations=delta)
    return torch.matmul(delta, S.mT.unsqueeze(-3))


def subset_masks(k: int, device: torch.device | str | None = None) -> Tensor:
    """All ``2^k`` subsets of ``k`` constraints as bool masks; row ``s`` holds the bits of ``s``.

    Returns:
        (2^k, k) bool; row 0 is the empty set and row ``2^k - 1`` the full set.
    """
    s = torch.arange(1 << k, device=device)[:, None]
    return (s >> torch.arange(k, device=device)) & 1 == 1


def _rowspace_bases(A: Tensor, rtol: float) -> Tensor:
    """Orthonormal bases of ``row(A_s)`` for every subset ``s`` of the rows of ``A``.

    For subset ``s`` the equality-constrained least squares
    ``argmin_z ||z - x||^2 s.t. A_s z = 0`` is ``z = x - Q_s x`` with the projector
    ``Q_s = A_s^+ A_s = A_s^T (A_s A_s^T)^+ A_s = V_s^T V_s``. ``V_s`` comes from an SVD of the
    rows themselves, in float64, so duplicate, collinear or zero rows give an exact projector
    (singular values below ``rtol * sigma_max`` count as zero) and never NaN; since
    ``||Q_s|| <= 1`` the candidates stay well conditioned in any dtype.

    Args:
        A: (K, n) constraint rows.

    Returns:
        V: (2^K, r, n) float64 on ``A``'s device, ``r = min(K, n)``, unused rows zero;
        ``V[0] = 0`` (empty set).
    """
    a = A.to(torch.float64)
    a_s = subset_masks(a.shape[0], a.device)[..., None] * a  # (S, K, n), other rows zeroed
    _, sv, vh = torch.linalg.svd(a_s, full_matrices=False)  # (S, r), (S, r, n)
    keep = sv > rtol * sv[..., :1]  # (S, r); all False for the empty set
    return vh * keep[..., None]


class _EnumerationOps(NamedTuple):
    """Precomputed operators of the 2^K active-set enumeration for fixed rows ``A``."""

    cons: Tensor  # (n, S * K): x -> unit-row constraint values A_unit (I - Q_s) x, all s
    proj: Tensor  # (n, S * n): x -> Q_s x for all subsets s (Q_s symmetric)
    n_sub: int
    k: int


def _enumeration_ops(A: Tensor, rtol: float, like: Tensor) -> _EnumerationOps:
    v64 = _rowspace_bases(A, rtol)  # (S, r, n)
    q64 = v64.mT @ v64  # (S, n, n) projectors onto row(A_s)
    a64 = A.to(torch.float64)
    a_unit = a64 / a64.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(torch.float64).tiny)
    cons = a_unit - a_unit @ q64  # (S, K, n)
    n_sub, k, n = cons.shape
    return _EnumerationOps(
        cons.reshape(n_sub * k, n).mT.to(like).contiguous(),
        q64.reshape(n_sub * n, n).mT.to(like).contiguous(),
        n_sub,
        k,
    )


def _project_enumerate(x: Tensor, e: _EnumerationOps, tol: Tensor) -> Tensor:
    """Best feasible active set per sample: x (M, n), tol (M,) -> correction z - x (M, n).

    Candidate ``s`` is ``z_s = x - Q_s x`` with objective ``||Q_s x||^2`` and constraint
    values ``A z_s = A (I - Q_s) x`` (rows scaled to unit norm so one tolerance per sample
    fits every row); infeasible candidates are masked and the cheapest one wins. All
    candidates of a chunk of samples come from two GEMMs against the stacked operators.
    """
    n_sub, k, n = e.n_sub, e.k, x.shape[-1]
    out = torch.empty_like(x)
    chunk = max(1, _QP_CHUNK // (n_sub * (n + k)))
    for lo in range(0, x.shape[0], chunk):  # chunks bound memory; each is one tensor program
        xc = x[lo : lo + chunk]  # (m, n)
        m = xc.shape[0]
        values = (xc @ e.cons).view(m, n_sub, k)  # normalised constraints at z_s
        qx = (xc @ e.proj).view(m, n_sub, n)  # Q_s x
        feasible = values.amin(-1) >= -tol[lo : lo + chunk, None]  # (m, S)
        feasible[:, -1] = True  # the full set projects onto null(A): always feasible
        objective = qx.square().sum(-1).masked_fill(~feasible, math.inf)  # (m, S)
        best = objective.argmin(-1)  # (m,)
        out[lo : lo + chunk] = -qx.gather(1, best[:, None, None].expand(m, 1, n))[:, 0]
    return out


def _project_cvxpy(x: Tensor, A: Tensor) -> Tensor:
    """General-QP fallback: project rows of x (M, n) onto {z : A z >= 0}; returns z - x (M, n).

    One problem holds all M samples (they are separable, so this equals M small QPs).
    Rare (only for more than ``max_enum`` high-force contacts) and runs on the CPU.
    """
    try:
        import cvxpy as cp
    except ImportError as err:  # pragma: no cover - cvxpy is a dependency
        raise ImportError("the safety QP fallback needs cvxpy: pip install cvxpy") from err
    solvers = cp.installed_solvers()
    if "CLARABEL" in solvers:
        solver, opts = "CLARABEL", {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
    elif "OSQP" in solvers:
        solver, opts = "OSQP", {"eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True}
    else:
        raise ImportError(f"the safety QP fallback needs CLARABEL or OSQP; cvxpy has {solvers}")
    xn = x.detach().cpu().double().numpy()
    an = A.detach().cpu().double().numpy()
    e = cp.Variable(xn.shape)  # correction z - x
    prob = cp.Problem(cp.Minimize(cp.sum_squares(e)), [(xn + e) @ an.T >= 0])
    try:
        prob.solve(solver=solver, **opts)
    except cp.error.SolverError:
        # tight tolerances can stall on badly scaled instances; the solver defaults still give
        # a feasible projection, which the controller needs more than the last digits
        logger.warning("safety QP: %s failed at tight tolerances, retrying with defaults", solver)
        prob.solve(solver=solver)
    if prob.status not in ("optimal", "optimal_inaccurate") or e.value is None:
        raise RuntimeError(f"safety QP fallback ({solver}) failed with status {prob.status}")
    return torch.as_tensor(e.value, dtype=x.dtype, device=x.device)


class SafetyQP:
    """The safety projection for one set of constraint rows, reusable within a control step.

    ``SafetyQP(A)(d, mu)`` solves, per sample, ``argmin_y ||y - d||^2  s.t.  A (mu + y) >= 0``
    (see :func:`safety_projection`). The ``2^K`` active-set operators (one batched SVD over
    the subsets, in float64) are built on the first call and kept; every call then costs two
    GEMMs and a gather per chunk of violating samples, so the planner projects its particles
    and its executed action with one set-up.

    Args:
        A: (K, n) constraint rows ``J_viol``, oriented so ``A u > 0`` is separation.
        max_enum: largest K solved by enumeration; above, a cvxpy QP.
        tol: relative feasibility tolerance, default ``1000 eps_dtype``.
        check: raise on NaN / inf rows.
    """

    def __init__(
        self, A: Tensor, *, max_enum: int = 8, tol: float | None = None, check: bool = True
    ) -> None:
        if check:
            _check_finite(J_viol=A)
        if A.ndim != 2:
            raise ValueError(f"A must be (K, n), got {tuple(A.shape)}")
        self.A, self.max_enum, self.tol = A, max_enum, tol
        self._ops: _EnumerationOps | None = None

    def __call__(self, d: Tensor, mu: Tensor, check: bool = True) -> tuple[Tensor, Tensor]:
        if check:
            _check_finite(perturbations=d, mu=mu)
        if self.A.shape[-1] != d.shape[-1]:
            raise ValueError(f"A must be (K, {d.shape[-1]}), got {tuple(self.A.shape)}")
        A = self.A.to(d)
        x = (mu.to(d) + d).expand(d.shape)  # (..., n)
        if A.shape[0] == 0:
            return d, torch.zeros(d.shape[:-1], dtype=torch.bool, device=d.device)
        r = x @ A.mT  # (..., K)
        modified = (r < 0).any(-1)  # (...)
        # only violating samples need work; the rest are returned bit for bit
        bad = modified.reshape(-1)  # (M,)
        xb = x.reshape(-1, x.shape[-1])[bad]  # (M_bad, n)
        y = d.reshape(-1, d.shape[-1]).clone()  # (M, n)
        if xb.shape[0] == 0:
            return y.view(x.shape), modified
        if A.shape[0] > self.max_enum:
            corr = _project_cvxpy(xb, A)
        else:
            eps = torch.finfo(d.dtype).eps
            ops = self._ops
            if ops is None or ops.proj.dtype != d.dtype or ops.proj.device != d.device:
                self._ops = _enumeration_ops(A, 100 * eps, d)
            rel = self.tol if self.tol is not None else 1000 * eps
            corr = _project_enumerate(xb, self._ops, rel * xb.norm(dim=-1))
        y[bad] += corr
        return y.view(x.shape), modified


def safety_projection(
    d: Tensor,
    mu: Tensor,
    A: Tensor,
    *,
    max_enum: int = 8,
    tol: float | None = None,
) -> tuple[Tensor, Tensor]:
    """Project perturbations onto the safety cone, per sample:
    ``argmin_y ||y - d||^2  s.t.  A (mu + y) >= 0``.

    For ``K <= max_enum`` constraints all ``2^K`` active sets are solved in closed form (the
    projection of ``x = mu + d`` onto ``null(A_s)``) for every sample at once; the feasible
    candidate with the lowest objective is the exact QP solution. Samples that already satisfy
    every constraint are returned unchanged (bit for bit). ``K == 0`` returns ``d``. For
    ``K > max_enum`` (2^K candidates would dominate the cost) the violating samples go to one
    cvxpy QP (CLARABEL, else OSQP) on the CPU. To project several batches against the same
    rows, build one :class:`SafetyQP` and call it.

    Args:
        d: (..., n) perturbations, e.g. (N, H, n).
        mu: nominal mean broadcastable to ``d``, e.g. (H, n).
        A: (K, n) constraint rows ``J_viol``, oriented so ``A u > 0`` is separation.
        max_enum: largest K solved by enumeration.
        tol: relative feasibility tolerance of the candidates, ``a_k z >= -tol |a_k| |x|``;
            default ``1000 eps_dtype`` (2.2e-13 in float64, 1.2e-4 in float32).

    Returns:
        y: (..., n) projected perturbations, same dtype/device as ``d``.
        modified: (...) bool, samples that violated a constraint and were projected.
    """
    _check_finite(perturbations=d, mu=mu, J_viol=A)  # one host sync for all three
    return SafetyQP(A, max_enum=max_enum, tol=tol, check=False)(d, mu, check=False)


def shape_perturbations(
    delta: Tensor,
    mu: Tensor,
    Jn: Tensor,
    forces: Tensor,
    cfg: ShapingConfig | None = None,
    check: bool = True,
) -> ShapedPerturbations:
    """Contact-aware sampling for one MPC step: active set, shaping, safety projection.

    Contacts are selected by masks over all taxels: active ``f > f_min`` enter the projectors
    with weight ``rho``; active contacts with ``f >= F_safe`` become QP constraints. With no
    active contact the projectors give ``S = sigma_null_eff I`` (the paper's K = 0 case).
    ``cfg.use_shaping`` / ``cfg.use_qp`` switch the two stages off for the ablations.

    Args:
        delta: (N, H, n) base perturbations in rad/s.
        mu: (H, n) nominal mean joint velocities in rad/s.
        Jn: (K_all, n) normal Jacobian rows of every taxel, ``Jn u > 0`` is separation;
            cast to ``delta``'s dtype and device, like ``forces``.
        forces: (K_all,) taxel normal forces in Newtons.
        cfg: hyper-parameters (paper defaults).
        check: raise on NaN / inf inputs (one host sync); callers that validated them
            already pass False.

    Returns:
        :class:`ShapedPerturbations` with the final (N, H, n) perturbations.
    """
    cfg = cfg if cfg is not None else ShapingConfig()
    Jn, forces = Jn.to(delta), forces.to(delta)
    if Jn.ndim != 2 or forces.shape != Jn.shape[:1]:
        raise ValueError(
            f"Jn must be (K_all, n) and forces (K_all,); got {tuple(Jn.shape)}, "
            f"{tuple(forces.shape)}"
        )
    if check:
        _check_finite(forces=forces, Jn=Jn, perturbations=delta, mu=mu)
    active = forces > cfg.f_min  # (K_all,)
    violating = active & (forces >= cfg.f_safe)  # (K_all,)
    if cfg.use_shaping:
        rho = force_weights(forces, cfg.f_sat, check=False)
        g_force, g_null = contact_projectors(Jn, rho, cfg.eps, mask=active, check=False)
        S = shaping_matrix(g_force, g_null, cfg.sigma_force, cfg.sigma_null, cfg.sigma_min)
        delta = apply_shaping(S, delta, check=False)
    if cfg.use_qp:
        qp = SafetyQP(Jn[violating], max_enum=cfg.qp_max_enum, check=False)
        delta, modified = qp(delta, mu, check=False)
    else:
        modified = torch.zeros(delta.shape[:-1], dtype=torch.bool, device=delta.device)
    return ShapedPerturbations(delta, modified, active, violating)
