"""Contact-aware shaping of MPPI perturbations and the safety projection QP.

Implements Sec. "Contact-Aware Action Sampling" and Appendix C of the paper:

1. active contacts ``C_t = {k : f_k > f_min}``, weights ``rho_k = sat(f_k / F_sat)``;
2. weighted normal Jacobian ``Jt = diag(sqrt(rho)) Jn`` and the contact-normal filter
   ``G_force = Jt^T (Jt Jt^T + eps I)^-1 Jt``, ``G_null = I - G_force``;
3. shaping ``S = sigma_force_eff G_force + sigma_null_eff G_null`` applied to every perturbation;
4. for contacts with ``f_k >= F_safe``: per rollout and step,
   ``argmin_y ||y - d||^2  s.t.  J_viol (mu + y) >= 0``  (rows oriented so ``Jn u > 0`` separates),
   solved by enumerating all ``2^K`` active sets for every sample at once (two GEMMs), or for
   more than ``qp_max_enum`` distinct rows by a batched dual active set (NNLS on the
   multipliers); both decide in float64 and round once to the samples' dtype.

The functions are pure and follow their inputs' device and dtype. ``contact_projectors``,
``shaping_matrix`` and ``apply_shaping`` batch over leading dimensions. ``step_shaping_matrix``
and the QP's set-up serve one control step: they work on K x n matrices, so they run in
float64 NumPy on the host and copy their results to the device. Inputs containing NaN or
inf raise ``ValueError`` (this costs one host sync per check).

Examples:
    >>> Jn = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> G_force, G_null = contact_projectors(Jn, torch.ones(2), eps=1e-12)
    >>> S = shaping_matrix(G_force, G_null)
    >>> y, modified = safety_projection(torch.tensor([[-1.0, 0.5, 2.0]]), torch.zeros(3), Jn)
    >>> y.tolist(), modified.tolist()
    ([[0.0, 0.5, 2.0]], [True])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "SafetyQP",
    "ShapedPerturbations",
    "ShapingConfig",
    "apply_shaping",
    "cone_rows",
    "contact_projectors",
    "force_weights",
    "host64",
    "safety_projection",
    "shape_perturbations",
    "shaping_matrix",
    "shaping_matrix_host",
    "step_shaping_matrix",
    "subset_masks",
]

_QP_CHUNK = 1 << 22  # max elements of a (samples, subsets, n + K) block in the enumeration
_QP_TOL = 1e-12  # relative feasibility tolerance of the float64 active-set tests (unit rows)
_CERT_TOL = 1e-9  # relative tolerance of the dual solver's optimality check
_RANK_RTOL = 100 * float(np.finfo(np.float64).eps)  # singular values counted as zero
_ROW_MERGE = 1e-12  # unit rows closer than this (max-norm) are one constraint
_TINY = float(np.finfo(np.float64).tiny)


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
    qp_max_enum: int = 8  # largest |C_viol| solved by 2^K enumeration; above: dual active set
    use_shaping: bool = True  # contact-conditioned shaping (False with use_qp=False: NoCaSa)
    use_qp: bool = True  # safety projection (False: "contact-aware" without QP ablation)
    # Force-continuous contact filter (off: the paper's). With the paper's small ridge the
    # filter G_force is a full projector onto a contact's normal as soon as f > f_min,
    # whatever rho, so the sampling distribution jumps whenever a contact starts or ends
    # (docs/results.md, scripts/jerk_probe.py). On: rho = sat((f - f_min) / (F_sat - f_min))
    # and a ridge eps_rel |Jn_k|^2 per contact, so a single contact's filter is
    # rho / (rho + eps_rel) times the projector: 0 at f_min, 0.8 at F_sat (eps_rel = 0.25).
    # Measured on the redesigned Maze (30 seeds): no change of jerk, SR or FV, so it is off.
    force_continuous: bool = False
    eps_rel: float = 0.25  # ridge of the force-continuous filter, relative to |Jn_k|^2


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


def force_weights(f: Tensor, f_sat: float) -> Tensor:
    """Contact weights ``rho = clamp(f / F_sat, 0, 1)``.

    Args:
        f: (..., K) taxel normal force magnitudes in Newtons.
        f_sat: saturation force ``F_sat`` in Newtons, > 0.

    Returns:
        (..., K) weights in [0, 1].
    """
    if not f_sat > 0:
        raise ValueError(f"f_sat must be positive, got {f_sat}")
    _check_finite(forces=f)
    return (f / f_sat).clamp(0.0, 1.0)


def contact_projectors(
    Jn: Tensor, rho: Tensor, eps: float = 1e-4, mask: Tensor | None = None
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


def step_shaping_matrix(Jn: Tensor, forces: Tensor, cfg: ShapingConfig) -> Tensor:
    """The shaping matrix ``S`` of one control step, from all taxels' rows and forces.

    The same math as :func:`force_weights`, :func:`contact_projectors` (with the active mask
    ``f > f_min``) and :func:`shaping_matrix`, for the one (K_all, n) instance a planner
    needs per step. Those are batched tensor programs of about 25 ops; on K x n matrices
    that is all per-op overhead, so this computes in float64 NumPy on the host (one copy
    each way, also for CUDA inputs) and is tested equal to them.

    Args:
        Jn: (K_all, n) normal Jacobian rows. forces: (K_all,) N.

    Returns:
        S: (n, n) in ``Jn``'s dtype and device.
    """
    S = shaping_matrix_host(host64(Jn), host64(forces), cfg)
    return torch.from_numpy(S).to(Jn)


def host64(t: Tensor) -> np.ndarray:
    """A float64 NumPy copy of a (small) tensor on any device (one device-to-host copy).

    The per-step contact algebra (shaping matrix, QP set-up, covariance factor) works on
    K x n matrices, where float64 NumPy on the host beats a batched tensor program.

    Examples:
        >>> host64(torch.tensor([1.5, 2.0]))
        array([1.5, 2. ])
    """
    return t.detach().cpu().numpy().astype(np.float64)


def shaping_matrix_host(jn: np.ndarray, f: np.ndarray, cfg: ShapingConfig) -> np.ndarray:
    """:func:`step_shaping_matrix` on float64 NumPy arrays.

    Args:
        jn: (K_all, n) normal Jacobian rows. f: (K_all,) taxel forces in Newtons.
        cfg: shaping hyper-parameters (``f_min``, ``f_sat``, ``eps`` and the sigmas).

    Returns:
        S: (n, n) float64.
    """
    if not cfg.eps > 0:
        raise ValueError(f"eps must be positive, got {cfg.eps}")
    if not cfg.f_sat > 0:
        raise ValueError(f"f_sat must be positive, got {cfg.f_sat}")
    n = jn.shape[-1]
    sf = math.sqrt(cfg.sigma_force**2 + cfg.sigma_min**2)
    sn = math.sqrt(cfg.sigma_null**2 + cfg.sigma_min**2)
    active = f > cfg.f_min
    S = sn * np.eye(n)
    if active.any():
        if cfg.force_continuous:
            rho = np.clip((f[active] - cfg.f_min) / (cfg.f_sat - cfg.f_min), 0.0, 1.0)
            ridge = cfg.eps_rel * np.diag(np.square(jn[active]).sum(-1))
        else:
            rho = np.clip(f[active] / cfg.f_sat, 0.0, 1.0)
            ridge = 0.0
        jt = np.sqrt(rho)[:, None] * jn[active]  # (K, n)
        gram = jt @ jt.T + ridge + cfg.eps * np.eye(jt.shape[0])
        try:
            chol = np.linalg.cholesky(gram)
        except np.linalg.LinAlgError as err:
            raise ValueError(f"Cholesky of Jt Jt^T + eps I failed (eps={cfg.eps})") from err
        half = np.linalg.solve(chol, jt)  # L^-1 Jt, so G_force = half^T half
        g_force = half.T @ half
        S += (sf - sn) * 0.5 * (g_force + g_force.T)  # sf G + sn (I - G)
    return S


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
    if S.ndim == 2:  # one S for everything: a flat GEMM (several times faster than 4-D)
        return (delta.reshape(-1, S.shape[-1]) @ S.mT).view(delta.shape)
    return torch.matmul(delta, S.mT.unsqueeze(-3))


def subset_masks(k: int, device: torch.device | str | None = None) -> Tensor:
    """All ``2^k`` subsets of ``k`` constraints as bool masks; row ``s`` holds the bits of ``s``.

    Returns:
        (2^k, k) bool; row 0 is the empty set and row ``2^k - 1`` the full set.
    """
    s = torch.arange(1 << k, device=device)[:, None]
    return (s >> torch.arange(k, device=device)) & 1 == 1


def cone_rows(A: np.ndarray) -> np.ndarray:
    """The rows of the cone ``{u : A u >= 0}`` in a canonical form: unit norm, no zero or
    duplicate rows.

    The cone is unchanged by positive row scaling, so unit rows describe it exactly and let
    one tolerance fit every row (a row of norm 1e-5 next to one of norm 1 is a constraint like
    any other, not rounding noise). Zero rows hold for every ``u`` and are dropped. A unit row
    within 1e-12 (max-norm) of an earlier one is merged into it: moving one unit row by
    ``delta`` moves the projection of ``x`` by at most about ``delta |x|``.

    Args:
        A: (K, n) constraint rows, any scale.

    Returns:
        (K', n) float64 unit rows, ``K' <= K``, in their original order.

    Examples:
        >>> cone_rows(np.array([[2.0, 0.0], [0.0, 0.0], [1e-5, 0.0], [0.0, -3.0]]))
        array([[ 1.,  0.],
               [ 0., -1.]])
    """
    a = np.asarray(A, dtype=np.float64)
    peak = np.abs(a).max(-1, initial=0.0)  # (K,); dividing by it first avoids underflow
    a = a[peak > 0] / peak[peak > 0, None]
    unit = a / np.sqrt((a * a).sum(-1, keepdims=True))
    close = np.abs(unit[:, None, :] - unit[None, :, :]).max(-1) <= _ROW_MERGE  # (K', K')
    duplicate = np.tril(close, -1).any(-1)  # same as an earlier row
    return unit[~duplicate]


_SUBSETS: dict[int, np.ndarray] = {}


def _subset_bits(k: int) -> np.ndarray:
    """(2^k, k, 1) float64 bits of every subset index (cached)."""
    if k not in _SUBSETS:
        _SUBSETS[k] = ((np.arange(1 << k)[:, None] >> np.arange(k)) & 1)[..., None].astype(float)
    return _SUBSETS[k]


def _rowspace_bases(A: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases of ``row(A_s)`` for every subset ``s`` of the rows of ``A``.

    For subset ``s`` the equality-constrained least squares
    ``argmin_z ||z - x||^2 s.t. A_s z = 0`` is ``z = x - Q_s x`` with the projector
    ``Q_s = A_s^+ A_s = A_s^T (A_s A_s^T)^+ A_s = V_s^T V_s``. ``V_s`` comes from an SVD of the
    rows themselves, in float64, so collinear rows give an exact projector (singular values
    below ``rtol * sigma_max`` count as zero) and never NaN. The SVD is backward stable, so
    the rows of ``A_s`` lie within rounding of ``row(V_s)`` however thin the wedge they span.

    Args:
        A: (K, n) float64 unit constraint rows.

    Returns:
        V: (S, r, n) per subset, its basis vectors in the first rows and zero rows after
        (``r = min(K, n)``; the empty set's are all zero);
        keep: (S, r) bool, which rows of ``V`` are basis vectors.
    """
    _, sv, vh = np.linalg.svd(_subset_bits(A.shape[0]) * A, full_matrices=False)
    keep = sv > rtol * sv[:, :1]  # (S, r); all False for the empty set
    return vh * keep[..., None], keep


class _EnumerationOps(NamedTuple):
    """Precomputed float64 operators of the 2^K active-set enumeration for fixed rows ``A``."""

    stacked: Tensor  # (n, K * S + R): [unit-row values A (I - Q_s) x, k-major | V x]
    neg_basis: Tensor  # (R, n): -V, maps the winner's coordinates to its correction
    segments: Tensor  # (R, S): sums squared coordinates per subset, ||Q_s x||^2 = ||V_s x||^2
    members: Tensor  # (S, R): segments^T, row s selects the coordinates of subset s
    n_sub: int
    k: int


def _enumeration_ops(a: np.ndarray, device: torch.device) -> _EnumerationOps:
    """The float64 operators for unit rows ``a`` (K, n) on ``device``."""
    k, n = a.shape
    n_sub = 1 << k
    vs, keep = _rowspace_bases(a, _RANK_RTOL)  # (S, r, n), (S, r)
    q = vs.transpose(0, 2, 1) @ vs  # (S, n, n) Q_s = V_s^T V_s
    cons = a - a @ q  # (S, K, n)
    V = vs[keep]  # (R, n)
    owner = np.nonzero(keep)[0]  # (R,) subset of each basis vector
    r, sk = len(owner), k * n_sub
    # one host buffer, one copy to the device, then views:
    # [stacked (n, sk + r) | -V (r, n) | members (S, r)]
    host = np.empty(n * (sk + r) + r * n + n_sub * r)
    stacked = host[: n * (sk + r)].reshape(n, sk + r)
    stacked[:, :sk] = cons.transpose(1, 0, 2).reshape(sk, n).T  # column k S + s: row k at z_s
    stacked[:, sk:] = V.T
    host[n * (sk + r) : n * (sk + r) + r * n] = -V.reshape(-1)
    members = np.zeros((n_sub, r))
    members[owner, np.arange(r)] = 1.0
    host[n * (sk + r) + r * n :] = members.reshape(-1)
    dev = torch.from_numpy(host).to(device)
    a0, a1 = n * (sk + r), n * (sk + r) + r * n
    members_t = dev[a1:].view(n_sub, r)
    return _EnumerationOps(
        dev[:a0].view(n, sk + r), dev[a0:a1].view(r, n), members_t.T, members_t, n_sub, k
    )


def _enumerate_chunk(x: Tensor, e: _EnumerationOps, rel: float) -> tuple[Tensor, Tensor]:
    S, sk = e.n_sub, e.n_sub * e.k
    out = x @ e.stacked  # (m, K S + R): all candidates' constraint values and coordinates
    values = out[:, :S]  # (m, S) worst row over the K constraints
    for k in range(1, e.k):  # K - 1 elementwise minima over contiguous (m, S) slabs
        values = torch.minimum(values, out[:, k * S : (k + 1) * S])
    coords = out[:, sk:]  # (m, R)
    violated = values[:, 0] < 0  # the empty set: A x itself
    feasible = values >= x.norm(dim=-1, keepdim=True).mul_(-rel)
    feasible[:, -1] = True  # the full set projects onto null(A): always feasible
    objective = torch.where(feasible, (coords * coords) @ e.segments, math.inf)  # (m, S)
    winner = e.members[objective.argmin(-1)]  # (m, R) selects the winner's coordinates
    return (coords * winner) @ e.neg_basis, violated  # the winner's -Q_s x


def _project_enumerate(x: Tensor, e: _EnumerationOps, rel: float) -> tuple[Tensor, Tensor]:
    """Best feasible active set per sample: float64 x (M, n) -> (correction z - x (M, n),
    violated (M,) bool).

    Candidate ``s`` is ``z_s = x - Q_s x`` with objective ``||Q_s x||^2 = ||V_s x||^2`` and
    constraint values ``A z_s = A (I - Q_s) x`` (unit rows, so one tolerance ``rel |x|`` per
    sample fits every row); infeasible candidates are masked and the cheapest one wins. The
    empty set (candidate ``x`` itself, objective 0) wins for every sample that satisfies the
    constraints, and its correction is exactly zero, so no sample needs to be singled out.
    All values and coordinates come from one GEMM against the stacked operators; the
    winner's correction ``-V_s^T (V_s x)`` from a second one after masking the other subsets'
    coordinates. Chunks of samples bound the memory.

    The tests run in float64 whatever the caller's dtype: a candidate that violates a row
    by ``tol |x|`` can lie ``tol |x| / sin(theta)`` from the minimiser when two rows meet at
    a small angle ``theta``, so a float32 tolerance (1e-4) picked wrong active sets on real
    taxel rows, 0.1-0.9 ``|x|`` away from the minimiser.
    """
    chunk = max(1, _QP_CHUNK // (e.n_sub * (x.shape[-1] + e.k)))
    if x.shape[0] <= chunk:
        return _enumerate_chunk(x, e, rel)
    parts = [_enumerate_chunk(x[lo : lo + chunk], e, rel) for lo in range(0, x.shape[0], chunk)]
    return torch.cat([c for c, _ in parts]), torch.cat([v for _, v in parts])


class _DualActiveSet:
    """Batched Lawson-Hanson active set on the dual of the projection onto ``{z : A z >= 0}``.

    By Moreau's decomposition the projection of ``x`` is ``z = x + A^T lam`` with
    ``lam = argmin_{lam >= 0} ||x + A^T lam||``, a nonnegative least-squares problem in the
    K multipliers; its passive set never holds more than ``rank(A) <= n`` rows, so it serves
    any K, where the 2^K enumeration cannot. Every sample runs its own active set, all at
    once: each iteration adds each sample's most violated row, or steps back to the
    boundary and drops the rows whose multiplier reached zero (Lawson and Hanson, 1974,
    ch. 23). On a passive set ``P`` the least-squares solution is ``lam_P = -A_P^{+T} x``
    and ``z = x - Q_P x`` (the projector is applied directly, so ``A z`` carries no
    rounding from large multipliers and rows dependent on ``P`` are never added). The
    samples share few passive sets, so these operators (float64 SVDs, stable for nearly
    parallel rows) are computed once per set on the host and cached for the instance.

    Args:
        a: (K, n) float64 unit rows, ``K <= 62`` (a passive set is an int64 bit mask).
        device: where the samples live.
    """

    def __init__(self, a: np.ndarray, device: torch.device) -> None:
        k, n = a.shape
        if k > 62:
            raise ValueError(f"the safety QP supports at most 62 distinct constraint rows, got {k}")
        self.host = a
        self.rows = torch.from_numpy(a).to(device)  # (K, n)
        self.bits = 1 << torch.arange(k, device=device)  # (K,) int64
        self._keys: dict[int, int] = {}
        self._ops = self.rows.new_zeros(0, n, k + n)  # (C, n, K + n): x @ op = [lam | z]

    def _operators(self, masks: Tensor) -> Tensor:
        """(m, n, K + n) operators ``[-A_P^{+T} | I - Q_P]`` for (m,) passive-set bit masks."""
        uniq, inverse = torch.unique(masks, return_inverse=True)
        keys = uniq.tolist()
        new = [b for b in keys if b not in self._keys]
        if new:
            k, n = self.host.shape
            member = (np.array(new)[:, None] >> np.arange(k)) & 1  # (U, K)
            at = self.host.T[None] * member[:, None, :]  # (U, n, K), other rows zeroed
            u, sv, vh = np.linalg.svd(at, full_matrices=False)  # at = u diag(sv) vh
            inv = np.where(sv > _RANK_RTOL * sv[:, :1], 1.0 / np.maximum(sv, _TINY), 0.0)
            ops = np.empty((len(new), n, k + n))
            ops[:, :, :k] = -(u * inv[:, None, :]) @ vh  # (-at^+)^T
            basis = u * (inv > 0)[:, None, :]  # (U, n, r) orthonormal basis of row(A_P)
            ops[:, :, k:] = np.eye(n) - basis @ basis.transpose(0, 2, 1)
            base = len(self._keys)
            self._keys.update((b, base + i) for i, b in enumerate(new))
            self._ops = torch.cat([self._ops, torch.from_numpy(ops).to(self._ops)])
        index = torch.tensor([self._keys[b] for b in keys], device=masks.device)
        return self._ops[index[inverse]]

    def solve(self, x: Tensor, tol: float, max_iter: int) -> tuple[Tensor, Tensor]:
        """Projections ``z`` (M, n) and multipliers ``lam`` (M, K) >= 0 of float64 ``x`` (M, n).

        A sample stops once no row outside its passive set is violated by more than
        ``tol |x|``. Raises ``RuntimeError`` if some sample needs more than ``max_iter``
        iterations.
        """
        a = self.rows
        m, k = x.shape[0], a.shape[0]
        out_z, out_lam = x.clone(), x.new_zeros(m, k)
        z, lam = x, out_lam.clone()
        passive = torch.zeros(m, k, dtype=torch.bool, device=x.device)
        add = torch.ones(m, dtype=torch.bool, device=x.device)  # (z, lam) solve passive set
        rows = torch.arange(m, device=x.device)  # original index of each working sample
        slack = x.norm(dim=-1).mul_(-tol)  # (m,)
        for _ in range(max_iter):
            w = torch.where(passive | ~add[:, None], math.inf, z @ a.mT)  # (m, K) free rows
            w_min, j = w.min(-1)
            done = add & (w_min >= slack)
            if bool(done.any()):
                out_z[rows[done]], out_lam[rows[done]] = z[done], lam[done]
                keep = ~done
                x, z, lam, passive, add, rows, slack, j = (
                    t[keep] for t in (x, z, lam, passive, add, rows, slack, j)
                )
                if rows.numel() == 0:
                    return out_z, out_lam
            passive = passive | ((self.bits == self.bits[j, None]) & add[:, None])
            sol = (x[:, None, :] @ self._operators((passive * self.bits).sum(-1)))[:, 0]
            s = sol[:, :k].masked_fill_(~passive, 0.0)  # the SVD leaves rounding elsewhere
            ok = (s > 0).logical_or_(~passive).all(-1)  # (m,) s is dual feasible: accept
            shrink = passive & (s <= 0)
            ratio = torch.where(shrink, lam / (lam - s).clamp_min(_TINY), math.inf)
            alpha = ratio.amin(-1, keepdim=True)  # (m, 1) step to the first zero multiplier
            drop = shrink & (ratio <= alpha) & ~ok[:, None]
            lam = torch.where(ok[:, None], s, (lam + alpha * (s - lam)).masked_fill_(drop, 0.0))
            z = torch.where(ok[:, None], sol[:, k:], z)
            passive = passive & ~drop
            add = ok
        raise RuntimeError(
            f"safety QP: the dual active set did not converge in {max_iter} iterations for "
            f"{rows.numel()} of {m} samples (K = {k} rows)"
        )


def _project_dual(
    x: Tensor, solver: _DualActiveSet, tol: float, max_iter: int
) -> tuple[Tensor, Tensor]:
    """:class:`_DualActiveSet` projection: float64 x (M, n) -> (correction z - x (M, n),
    violated (M,) bool).

    Only samples violating a row by more than ``tol |x|`` are solved (one gather). Every
    solution is then checked against the optimality conditions of the QP itself, in
    float64, each relative to its scale: primal feasibility ``A z >= 0``, stationarity
    ``z - x = A^T lam``, complementary slackness ``lam_k a_k z = 0`` (``lam >= 0`` holds
    by construction), each to 1e-9. A failed check raises ``RuntimeError`` instead of
    returning an inexact projection.
    """
    a = solver.rows
    w = x @ a.mT  # (M, K)
    violated = (w < 0).any(-1)
    corr = torch.zeros_like(x)
    work = torch.nonzero(w.amin(-1) < x.norm(dim=-1).mul_(-tol)).squeeze(-1)
    if work.numel() == 0:
        return corr, violated
    xs = x[work]
    z, lam = solver.solve(xs, tol, max_iter)  # (m, n), (m, K)
    w = z @ a.mT
    size = xs.norm(dim=-1)  # (m,)
    big = size + lam.sum(-1)  # scale of the rounding in A^T lam
    residual = torch.stack(
        [
            (-w.amin(-1)).clamp_min(0.0) / size,  # primal feasibility
            (z - xs - lam @ a).norm(dim=-1) / big,  # stationarity
            (lam * w.abs()).sum(-1) / (size * big),  # complementary slackness
        ]
    )  # (3, m)
    worst = float(residual.max())
    if worst > _CERT_TOL:
        n_bad = int((residual > _CERT_TOL).any(0).sum())
        raise RuntimeError(
            f"safety QP: the dual active-set solution of {n_bad} sample(s) fails the "
            f"optimality check (K = {a.shape[0]} rows, worst relative residual {worst:.1e})"
        )
    corr[work] = z - xs
    return corr, violated


class SafetyQP:
    """The safety projection for one set of constraint rows, reusable within a control step.

    ``SafetyQP(A)(d, mu)`` solves, per sample, ``argmin_y ||y - d||^2  s.t.  A (mu + y) >= 0``
    (see :func:`safety_projection`). The rows are brought to unit norm and duplicates merged
    (:func:`cone_rows`; the cone does not change). The solver's decisions and corrections
    are computed in float64 whatever the samples' dtype, and each result is rounded once to
    it, so a float32 answer is the exact minimiser to float32 rounding. With at most
    ``max_enum`` distinct rows all ``2^K`` active sets are tested at once: their operators
    (one batched SVD over the subsets, float64 NumPy) are built on the first call and kept,
    and every call then costs two GEMMs over all samples plus elementwise work, with no
    gather of the violating samples (their host sync and copies cost more than the
    arithmetic they save). With more rows a batched dual active set runs on the violating
    samples (:class:`_DualActiveSet`), its answers checked against the QP's optimality
    conditions. The planner projects its particles and its executed action with one set-up.

    Args:
        A: (K, n) constraint rows ``J_viol``, oriented so ``A u > 0`` is separation.
        max_enum: largest number of distinct rows solved by enumeration; above, the dual
            active set (at most 62 distinct rows).
        tol: relative feasibility tolerance of the active-set tests, ``a_k z >= -tol |x|``
            for unit rows ``a_k``; default 1e-12.
        check: raise on NaN / inf rows.
        host_rows: optional float64 copy of ``A``, saves one device-to-host copy.
        max_iter: iteration cap of the dual active set, default ``10 K + 20``.
    """

    def __init__(
        self,
        A: Tensor,
        *,
        max_enum: int = 8,
        tol: float | None = None,
        check: bool = True,
        host_rows: np.ndarray | None = None,
        max_iter: int | None = None,
    ) -> None:
        if check:
            _check_finite(J_viol=A)
        if A.ndim != 2:
            raise ValueError(f"A must be (K, n), got {tuple(A.shape)}")
        self.A, self.max_enum, self.max_iter = A, max_enum, max_iter
        self.tol = tol if tol is not None else _QP_TOL
        self._host = host_rows
        self._rows: np.ndarray | None = None  # (K', n) unit rows, from cone_rows
        self._solver: _EnumerationOps | _DualActiveSet | None = None

    @property
    def rows(self) -> np.ndarray:
        """(K', n) float64 unit rows of the cone, as the solver uses them."""
        if self._rows is None:
            self._rows = cone_rows(self._host if self._host is not None else host64(self.A))
        return self._rows

    def __call__(self, d: Tensor, mu: Tensor, check: bool = True) -> tuple[Tensor, Tensor]:
        """Projected perturbations ``y`` (..., n) of ``d`` around ``mu`` and the (...) bool
        mask of the samples that were modified; satisfied samples are ``d`` bit for bit."""
        if check:
            _check_finite(perturbations=d, mu=mu)
        self._check_width(d)
        if self.A.shape[0] == 0:
            return d, torch.zeros(d.shape[:-1], dtype=torch.bool, device=d.device)
        d64 = d.to(torch.float64)
        x = (mu.to(d64) + d64).expand(d.shape)
        corr, modified = self._correction(x)
        return (d64 + corr).to(d.dtype), modified  # a satisfied sample's correction is zero

    def project(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Project points ``x`` (..., n) themselves onto ``{z : A z >= 0}``: ``(z, modified)``.

        The same QP with ``mu = 0``; saves forming ``x - mu`` when the caller has ``x``.
        """
        self._check_width(x)
        if self.A.shape[0] == 0:
            return x, torch.zeros(x.shape[:-1], dtype=torch.bool, device=x.device)
        x64 = x.to(torch.float64)
        corr, modified = self._correction(x64)
        return (x64 + corr).to(x.dtype), modified

    def _check_width(self, d: Tensor) -> None:
        if self.A.shape[-1] != d.shape[-1]:
            raise ValueError(f"A must be (K, {d.shape[-1]}), got {tuple(self.A.shape)}")

    def _correction(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """``z - x`` (..., n) for float64 points ``x`` and the (...) mask of violating ones."""
        xf = x.reshape(-1, x.shape[-1])  # (M, n)
        a = self.rows
        k = a.shape[0]
        if k == 0:  # only zero rows: every point satisfies them
            corr, modified = torch.zeros_like(xf), xf.new_zeros(xf.shape[0], dtype=torch.bool)
        elif k > self.max_enum:
            solver = self._solver
            if not isinstance(solver, _DualActiveSet) or solver.rows.device != x.device:
                solver = self._solver = _DualActiveSet(a, x.device)
            max_iter = self.max_iter if self.max_iter is not None else 10 * k + 20
            corr, modified = _project_dual(xf, solver, self.tol, max_iter)
        else:
            ops = self._solver
            if not isinstance(ops, _EnumerationOps) or ops.stacked.device != x.device:
                ops = self._solver = _enumeration_ops(a, x.device)
            corr, modified = _project_enumerate(xf, ops, self.tol)
        return corr.view(x.shape), modified.view(x.shape[:-1])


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

    The rows are scaled to unit norm first (the cone is invariant to it), zero rows dropped
    and duplicates merged. For ``K <= max_enum`` distinct rows all ``2^K`` active sets are
    solved in closed form (the projection of ``x = mu + d`` onto ``null(A_s)``) for every
    sample at once; the feasible candidate with the lowest objective is the exact QP
    solution. Above, a batched dual active set (Lawson-Hanson NNLS on the multipliers)
    solves the violating samples and its answers are checked against the QP's optimality
    conditions (``RuntimeError`` if one fails). Both decide and compute in float64 and round
    once to ``d``'s dtype, so the answer is the exact minimiser to that dtype's rounding.
    Samples that already satisfy every constraint are returned unchanged (bit for bit).
    ``K == 0`` returns ``d``. To project several batches against the same rows, build one
    :class:`SafetyQP` and call it.

    Args:
        d: (..., n) perturbations, e.g. (N, H, n).
        mu: nominal mean broadcastable to ``d``, e.g. (H, n).
        A: (K, n) constraint rows ``J_viol``, oriented so ``A u > 0`` is separation.
        max_enum: largest number of distinct rows solved by enumeration.
        tol: relative feasibility tolerance of the active-set tests,
            ``a_k z >= -tol |x|`` for unit rows ``a_k``; default 1e-12.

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
    _check_finite(forces=forces, Jn=Jn, perturbations=delta, mu=mu)  # one host sync
    active = forces > cfg.f_min  # (K_all,)
    violating = active & (forces >= cfg.f_safe)  # (K_all,)
    if cfg.use_shaping:
        delta = apply_shaping(step_shaping_matrix(Jn, forces, cfg), delta, check=False)
    if cfg.use_qp:
        qp = SafetyQP(Jn[violating], max_enum=cfg.qp_max_enum, check=False)
        delta, modified = qp(delta, mu, check=False)
    else:
        modified = torch.zeros(delta.shape[:-1], dtype=torch.bool, device=delta.device)
    return ShapedPerturbations(delta, modified, active, violating)
