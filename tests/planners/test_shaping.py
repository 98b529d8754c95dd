"""Tests of tactic.planners.shaping against independent references (numpy, cvxpy, NNLS)."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
import torch
from scipy.optimize import nnls

from tactic.planners import shaping
from tactic.planners.shaping import (
    ShapingConfig,
    apply_shaping,
    contact_projectors,
    force_weights,
    safety_projection,
    shape_perturbations,
    shaping_matrix,
    step_shaping_matrix,
    subset_masks,
)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
F64 = torch.float64
SF_EFF = math.sqrt(1.0**2 + 0.1**2)  # sigma_force_eff at the paper's defaults
SN_EFF = math.sqrt(0.7**2 + 0.1**2)  # sigma_null_eff


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------- weights and projectors


def test_force_weights():
    f = torch.tensor([-1.0, 0.0, 2.5, 10.0, 40.0])
    torch.testing.assert_close(force_weights(f, 10.0), torch.tensor([0.0, 0.0, 0.25, 1.0, 1.0]))
    with pytest.raises(ValueError):
        force_weights(torch.tensor([1.0, float("nan")]), 10.0)
    with pytest.raises(ValueError):
        force_weights(f, 0.0)


def _reference_projector(jn: np.ndarray, rho: np.ndarray, eps: float) -> np.ndarray:
    jt = np.sqrt(rho)[:, None] * jn
    return jt.T @ np.linalg.inv(jt @ jt.T + eps * np.eye(len(rho))) @ jt


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_projector_identities(dtype):
    gen = _gen(0)
    jn = torch.randn(4, 7, generator=gen, dtype=F64)
    rho = torch.tensor([1.0, 0.5, 0.2, 0.9], dtype=F64)
    g_force, g_null = contact_projectors(jn.to(dtype), rho.to(dtype), eps=1e-4)
    assert g_force.dtype == dtype and g_force.shape == (7, 7)
    eye = torch.eye(7, dtype=dtype)
    torch.testing.assert_close(g_force + g_null, eye)
    torch.testing.assert_close(g_force, g_force.mT)
    ref = _reference_projector(jn.numpy(), rho.numpy(), 1e-4)
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(g_force.double().numpy(), ref, atol=atol)
    evals = torch.linalg.eigvalsh(g_force.double())
    assert float(evals.min()) > -1e-6 and float(evals.max()) < 1 + 1e-6


def test_projector_recovers_orthogonal_projector_as_eps_vanishes():
    gen = _gen(1)
    jn = torch.randn(3, 7, generator=gen, dtype=F64)
    rho = torch.tensor([1.0, 0.3, 0.6], dtype=F64)
    jt = (rho.sqrt()[:, None] * jn).numpy()
    ortho = np.linalg.pinv(jt) @ jt  # orthogonal projector onto row(Jt)
    g_force, _ = contact_projectors(jn, rho, eps=1e-10)
    np.testing.assert_allclose(g_force.numpy(), ortho, atol=1e-8)
    torch.testing.assert_close(g_force @ g_force, g_force, atol=1e-8, rtol=0)
    # with the paper's eps it is only approximately idempotent, but never worse than eps / s_min^2
    g_paper, _ = contact_projectors(jn, rho, eps=1e-4)
    s_min = np.linalg.svd(jt, compute_uv=False).min()
    assert np.abs(g_paper.numpy() - ortho).max() < 2e-4 / s_min**2


def test_projector_duplicate_and_sign_flipped_rows():
    gen = _gen(2)
    row = torch.randn(1, 7, generator=gen, dtype=F64)
    jn = torch.cat([row, row, -row])  # redundant contacts: same span as one row
    g_force, _ = contact_projectors(jn, torch.ones(3, dtype=F64), eps=1e-10)
    assert torch.isfinite(g_force).all()
    ortho = (row.T @ row) / row.square().sum()
    torch.testing.assert_close(g_force, ortho, atol=1e-8, rtol=0)


def test_projector_empty_contact_set():
    for jn, rho, mask in [
        (torch.zeros(0, 7), torch.zeros(0), None),
        (torch.randn(3, 7), torch.ones(3), torch.zeros(3, dtype=torch.bool)),
        (torch.randn(3, 7), torch.zeros(3), None),
    ]:
        g_force, g_null = contact_projectors(jn, rho, mask=mask)
        assert torch.equal(g_force, torch.zeros(7, 7))
        assert torch.equal(g_null, torch.eye(7))
    g_force, g_null = contact_projectors(torch.zeros(5, 0, 7), torch.zeros(5, 0))
    assert g_force.shape == (5, 7, 7) and torch.equal(g_null, torch.eye(7).expand(5, 7, 7))


def test_masked_rows_equal_dropped_rows_and_batching():
    gen = _gen(3)
    jn = torch.randn(2, 6, 7, generator=gen, dtype=F64)  # two environments, 6 taxels
    rho = torch.rand(2, 6, generator=gen, dtype=F64)
    mask = torch.tensor([[1, 0, 1, 1, 0, 0], [0, 0, 0, 1, 0, 1]], dtype=torch.bool)
    g_force, g_null = contact_projectors(jn, rho, mask=mask)  # (2, 7, 7)
    assert g_force.shape == (2, 7, 7)
    for b in range(2):
        keep = mask[b]
        ref, _ = contact_projectors(jn[b, keep], rho[b, keep])
        torch.testing.assert_close(g_force[b], ref, atol=1e-12, rtol=0)
        np.testing.assert_allclose(
            g_force[b].numpy(),
            _reference_projector(jn[b, keep].numpy(), rho[b, keep].numpy(), 1e-4),
            atol=1e-12,
        )


def test_projector_input_validation():
    jn = torch.randn(2, 7)
    with pytest.raises(ValueError, match="Jn"):
        contact_projectors(jn.index_fill(0, torch.tensor([1]), float("inf")), torch.ones(2))
    with pytest.raises(ValueError, match="rho"):
        contact_projectors(jn, torch.tensor([1.0, float("nan")]))
    with pytest.raises(ValueError):
        contact_projectors(jn, torch.ones(2), eps=0.0)
    with pytest.raises(ValueError):
        contact_projectors(jn, torch.ones(2), mask=torch.ones(2))


# ---------------------------------------------------------------- shaping matrix


def test_shaping_amplifies_contact_normal_subspace():
    gen = _gen(4)
    jn = torch.randn(2, 7, generator=gen, dtype=F64)
    g_force, g_null = contact_projectors(jn, torch.ones(2, dtype=F64), eps=1e-12)
    S = shaping_matrix(g_force, g_null)
    v_row = jn.T @ torch.randn(2, generator=gen, dtype=F64)  # in row(Jn)
    basis_null = torch.linalg.svd(jn).Vh[2:]  # (5, 7), orthonormal nullspace
    v_null = basis_null.T @ torch.randn(5, generator=gen, dtype=F64)
    torch.testing.assert_close(S @ v_row, SF_EFF * v_row, atol=1e-9, rtol=0)
    torch.testing.assert_close(S @ v_null, SN_EFF * v_null, atol=1e-9, rtol=0)
    gain_row = (S @ v_row).norm() / v_row.norm()
    gain_null = (S @ v_null).norm() / v_null.norm()
    torch.testing.assert_close(gain_row / gain_null, torch.tensor(SF_EFF / SN_EFF, dtype=F64))
    # no contact: uniform scale sigma_null_eff
    g0, n0 = contact_projectors(torch.zeros(0, 7), torch.zeros(0))
    torch.testing.assert_close(shaping_matrix(g0, n0), SN_EFF * torch.eye(7))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_apply_shaping_matches_per_vector_product(device, dtype):
    gen = _gen(5)
    S = torch.randn(7, 7, generator=gen, dtype=F64)
    delta = torch.randn(6, 4, 7, generator=gen, dtype=F64)
    out = apply_shaping(S.to(device, dtype), delta.to(device, dtype))
    assert out.dtype == dtype and out.device.type == device and out.shape == (6, 4, 7)
    ref = np.stack([[S.numpy() @ delta[j, i].numpy() for i in range(4)] for j in range(6)])
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(out.cpu().double().numpy(), ref, atol=atol)
    # batched environments: S (B, n, n) with delta (B, N, H, n)
    Sb, db = torch.randn(3, 7, 7, dtype=F64), torch.randn(3, 6, 4, 7, dtype=F64)
    outb = apply_shaping(Sb, db)
    for b in range(3):
        torch.testing.assert_close(outb[b], apply_shaping(Sb[b], db[b]))
    with pytest.raises(ValueError):
        apply_shaping(S, delta.index_fill(0, torch.tensor([0]), float("nan")))


# ---------------------------------------------------------------- safety QP


def _cvxpy_reference(d: torch.Tensor, mu: torch.Tensor, A: torch.Tensor) -> np.ndarray:
    """Per-sample QP argmin ||y - d||^2 s.t. A (mu + y) >= 0, one small problem per sample."""
    n = d.shape[-1]
    dd = d.reshape(-1, n).numpy()
    mm = mu.expand(d.shape).reshape(-1, n).numpy()
    y, dp, mp = cp.Variable(n), cp.Parameter(n), cp.Parameter(n)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(y - dp)), [A.numpy() @ (mp + y) >= 0])
    out = []
    for di, mi in zip(dd, mm, strict=True):
        dp.value, mp.value = di, mi
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        out.append(y.value)
    return np.array(out).reshape(d.shape)


def _instance(kind: str, seed: int):
    gen = _gen(seed)
    n = 7

    def randn(*shape):
        return torch.randn(*shape, generator=gen, dtype=F64)

    if kind == "random":
        A = randn(3, n)
    elif kind == "duplicate":
        a = randn(2, n)
        A = torch.cat([a, a[:1], a[1:]])  # two rows each present twice
    elif kind == "collinear":
        a = randn(2, n)
        A = torch.cat([a, 2.5 * a[:1], -0.5 * a[1:]])  # positive and negative multiples
    elif kind == "zero_row":
        A = torch.cat([randn(2, n), torch.zeros(1, n)])
    elif kind == "many":
        A = randn(6, n)
    else:  # "into_contact": nominal pushes hard into every constraint
        A = randn(4, n)
    d = randn(6, 5, n)  # (N, H, n)
    mu = 0.5 * randn(5, n)  # (H, n)
    if kind == "into_contact":
        mu = mu - 3.0 * A.sum(0)
    return d, mu, A


QP_KINDS = ["random", "duplicate", "collinear", "zero_row", "many", "into_contact"]


@pytest.mark.parametrize("kind", QP_KINDS)
def test_qp_matches_cvxpy(kind):
    d, mu, A = _instance(kind, seed=10 + QP_KINDS.index(kind))
    y, modified = safety_projection(d, mu, A)
    assert y.shape == d.shape and modified.shape == d.shape[:-1]
    np.testing.assert_allclose(y.numpy(), _cvxpy_reference(d, mu, A), atol=1e-6)
    values = (mu + y) @ A.T
    assert float(values.min()) >= -1e-9
    feasible = ((mu + d) @ A.T >= 0).all(-1)
    assert torch.equal(modified, ~feasible)
    assert torch.equal(y[feasible], d[feasible])  # bit for bit
    if kind == "into_contact":
        assert bool(modified.all())


@pytest.mark.parametrize("kind", QP_KINDS)
def test_qp_kkt_conditions(kind):
    """Moreau/KKT: y - d = A^T lam with lam >= 0 supported on the active constraints."""
    d, mu, A = _instance(kind, seed=30 + QP_KINDS.index(kind))
    y, _ = safety_projection(d, mu, A)
    x = (mu + d).reshape(-1, 7).numpy()
    z = (mu + y).reshape(-1, 7).numpy()
    An = A.numpy()
    for xi, zi in zip(x, z, strict=True):
        active = np.abs(An @ zi) <= 1e-9 * max(1.0, np.abs(xi).max())
        if not active.any():
            np.testing.assert_allclose(zi, xi, atol=1e-12)
            continue
        _, residual = nnls(An[active].T, zi - xi)
        assert residual < 1e-8


def test_qp_chunking_does_not_change_the_result(monkeypatch):
    d, mu, A = _instance("many", seed=40)
    y, _ = safety_projection(d, mu, A)
    monkeypatch.setattr(shaping, "_QP_CHUNK", 64 * 13 * 3)  # 3 samples per chunk
    y_chunked, _ = safety_projection(d, mu, A)
    torch.testing.assert_close(y_chunked, y, atol=1e-14, rtol=0)


def test_qp_fallback_above_cap_matches_enumeration():
    gen = _gen(50)
    A = torch.randn(10, 7, generator=gen, dtype=F64)
    d = torch.randn(3, 4, 7, generator=gen, dtype=F64)
    mu = 0.3 * torch.randn(4, 7, generator=gen, dtype=F64)
    y_fallback, mod_fallback = safety_projection(d, mu, A, max_enum=8)  # dual active set
    y_enum, mod_enum = safety_projection(d, mu, A, max_enum=10)  # 1024 active sets
    assert torch.equal(mod_fallback, mod_enum) and bool(mod_enum.any())
    np.testing.assert_allclose(y_fallback.numpy(), y_enum.numpy(), atol=1e-12)
    assert float(((mu + y_fallback) @ A.T).min()) >= -1e-12
    assert float(((mu + y_enum) @ A.T).min()) >= -1e-12


def test_qp_project_equals_the_perturbation_form():
    """``SafetyQP(A).project(x)`` is the QP around mu = 0, the planner's form."""
    d, mu, A = _instance("random", seed=12)
    qp = shaping.SafetyQP(A)
    x = mu + d
    z, modified = qp.project(x)
    y, modified_ref = qp(x, torch.zeros(7, dtype=F64))
    torch.testing.assert_close(z, y, atol=0, rtol=0)
    assert torch.equal(modified, modified_ref)
    y_mu, _ = qp(d, mu)
    torch.testing.assert_close(z, mu + y_mu, atol=1e-12, rtol=0)


def test_qp_no_constraints_and_all_feasible():
    d, mu = torch.randn(4, 3, 7), torch.randn(3, 7)
    y, modified = safety_projection(d, mu, torch.zeros(0, 7))
    assert y is d and not bool(modified.any())
    A = torch.randn(2, 7)
    # a nominal with A mu = 50: every small perturbation stays on the separating side
    mu_safe = torch.linalg.pinv(A) @ torch.full((2,), 50.0)
    y, modified = safety_projection(0.01 * d, mu_safe, A)
    assert not bool(modified.any()) and torch.equal(y, 0.01 * d)


@pytest.mark.parametrize("device", DEVICES)
def test_qp_float32_close_to_float64(device):
    d, mu, A = _instance("collinear", seed=60)
    y64, m64 = safety_projection(d, mu, A)
    y32, m32 = safety_projection(*(t.to(device, torch.float32) for t in (d, mu, A)))
    assert y32.dtype == torch.float32 and y32.device.type == device
    assert torch.equal(m32.cpu(), m64)
    np.testing.assert_allclose(y32.cpu().double().numpy(), y64.numpy(), atol=1e-4)
    assert float(((mu + y32.cpu().double()) @ A.T).min()) >= -1e-4


def test_qp_rejects_non_finite():
    d, mu, A = torch.randn(2, 3, 7), torch.randn(3, 7), torch.randn(2, 7)
    bad = torch.tensor(float("nan"))
    with pytest.raises(ValueError, match="perturbations"):
        safety_projection(d.index_fill(0, torch.tensor([1]), bad), mu, A)
    with pytest.raises(ValueError, match="mu"):
        safety_projection(d, mu.index_fill(0, torch.tensor([1]), float("inf")), A)
    with pytest.raises(ValueError, match="J_viol"):
        safety_projection(d, mu, A.index_fill(0, torch.tensor([1]), bad))
    with pytest.raises(ValueError):
        safety_projection(d, mu, torch.randn(2, 6))


# ---------------------------------------------------------------- safety QP: exact in float32

EPS32 = float(np.finfo(np.float32).eps)


def _assert_kkt(x: np.ndarray, z: np.ndarray, A: np.ndarray, tol: float, lam=None) -> None:
    """The QP's optimality conditions for ``z = argmin ||z - x||^2 s.t. A z >= 0``, in float64.

    Multipliers are ``lam`` if given, else recovered from ``z`` alone: NNLS of ``z - x`` on
    the rows active at ``z``. Checked per sample relative to its scale: primal feasibility
    ``a_k z >= 0`` (unit rows), dual feasibility ``lam >= 0``, stationarity
    ``z - x = A^T lam`` and complementary slackness ``lam_k a_k z = 0``.
    """
    norms = np.linalg.norm(A, axis=1)
    unit = A / norms[:, None]
    for i, (xi, zi) in enumerate(zip(x, z, strict=True)):
        size = np.linalg.norm(xi)
        w = unit @ zi  # (K,) unit-row constraint values
        if lam is None:
            mu = np.zeros(len(A))
            act = np.abs(w) <= 1e-9 * size
            if act.any():
                mu[act] = nnls(unit[act].T, zi - xi, maxiter=100 * len(A))[0]
        else:
            mu = lam[i] * norms  # multipliers of the unit rows
        scale = size + mu.sum()
        assert w.min() >= -tol * size, ("primal", i, w.min() / size)
        assert mu.min() >= 0.0, ("dual", i)
        stat = np.linalg.norm(zi - xi - unit.T @ mu) / scale
        assert stat <= tol, ("stationarity", i, stat)
        comp = float(mu @ np.abs(w)) / (size * scale)
        assert comp <= tol, ("complementarity", i, comp)


def _exact_projection(x: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Independent reference: Moreau's ``z = x + A^T lam``, ``lam = NNLS(A^T, -x)`` per sample
    (scipy's Lawson-Hanson, float64, on the rows as given), certified by :func:`_assert_kkt`."""
    lam = np.array([nnls(A.T, -xi, maxiter=100 * len(A))[0] for xi in x])
    z = x + lam @ A
    _assert_kkt(x, z, A, 1e-10, lam=lam)
    return z


@pytest.fixture(scope="module")
def kinova():
    from tactic.robots import load_robot

    return load_robot("kinova3")


def _taxel_rows(robot, rng: np.random.Generator, k: int) -> np.ndarray:
    """Normal Jacobian rows of ``k`` distinct taxels at a random configuration, (k, 7)."""
    lo = np.maximum(robot.q_min.double().numpy(), -np.pi)
    hi = np.minimum(robot.q_max.double().numpy(), np.pi)
    idx = rng.choice(robot.n_taxels, k, replace=False)
    return robot.contact_rows_numpy(rng.uniform(lo, hi), idx)[1]


def _rows(kind: str, k: int, rng: np.random.Generator, robot) -> np.ndarray:
    if kind == "taxel":
        return _taxel_rows(robot, rng, k)
    if kind.startswith("wedge"):  # k rows within a tiny angle of one direction
        theta = float(kind.split("-", 1)[1])
        return rng.standard_normal(7) + theta * rng.standard_normal((k, 7))
    # "scaled": norms 1e-3..1e3, and two rows 1e5 apart
    A = rng.standard_normal((k, 7)) * 10.0 ** rng.uniform(-3, 3, (k, 1))
    A[0] *= 1e5 / np.linalg.norm(A[0])
    A[1] /= np.linalg.norm(A[1])
    return A


ROW_SETS = (
    [("taxel", k) for k in (2, 4, 6, 8, 10, 12, 22)]
    + [(f"wedge-{t}", k) for t in ("1e-3", "1e-5") for k in (2, 3, 5)]
    + [("scaled", k) for k in (3, 6, 10)]
)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("solver", ["enumeration", "dual"])
@pytest.mark.parametrize(("kind", "k"), ROW_SETS, ids=[f"{r}-{k}" for r, k in ROW_SETS])
def test_qp_is_the_exact_minimiser_to_rounding(kind, k, solver, dtype, kinova):
    """Real taxel rows, thin wedges and badly scaled rows against the exact minimiser: in
    float32 (the planner's dtype) within 2 eps32 |x| of it and feasible to 2 eps32 |x|; in
    float64 all optimality conditions to 1e-9. The old float32 enumeration was up to 0.9 |x|
    off on taxel rows and infeasible by 0.9 |x| on rows 1e5 apart."""
    if solver == "enumeration" and k > 10:
        pytest.skip("2^K enumeration above K = 10")
    rng = np.random.default_rng([k, len(kind), ROW_SETS.index((kind, k))])
    for _ in range(3):
        A = _rows(kind, k, rng, kinova)
        x = rng.standard_normal((150, 7)) * 0.7 - 0.3 * A.sum(0) / np.abs(A).max()
        xt = torch.from_numpy(x).to(dtype)
        max_enum = 10 if solver == "enumeration" else 0
        qp = shaping.SafetyQP(torch.from_numpy(A).to(dtype), max_enum=max_enum, host_rows=A)
        z, modified = qp.project(xt)
        assert z.dtype == dtype and bool(modified.any())
        x64, z64 = xt.double().numpy(), z.double().numpy()
        ref = _exact_projection(x64, A)
        size = np.linalg.norm(x64, axis=1)
        dist = np.linalg.norm(z64 - ref, axis=1) / size
        unit = A / np.linalg.norm(A, axis=1, keepdims=True)
        if dtype == torch.float32:
            assert dist.max() <= 2 * EPS32
            assert ((z64 @ unit.T).min(1) / size).min() >= -2 * EPS32
        else:
            assert dist.max() <= 1e-9
            _assert_kkt(x64, z64, A, 1e-9)
        assert torch.equal(z[~modified], xt[~modified])  # satisfied samples bit for bit


def test_qp_is_invariant_to_row_scaling_duplicates_and_zero_rows():
    gen = _gen(80)
    A = torch.randn(4, 7, generator=gen, dtype=F64)
    d = torch.randn(6, 5, 7, generator=gen, dtype=F64)
    mu = 0.3 * torch.randn(5, 7, generator=gen, dtype=F64) - A.sum(0)
    y, modified = safety_projection(d, mu, A)
    scales = torch.tensor([1e-4, 3.0, 1e5, 0.5], dtype=F64)[:, None]
    redundant = torch.cat([scales * A, torch.zeros(2, 7, dtype=F64), 7.0 * A[:2]])
    assert shaping.cone_rows(redundant.numpy()).shape == (4, 7)
    y2, modified2 = safety_projection(d, mu, redundant)
    torch.testing.assert_close(y2, y, atol=1e-14, rtol=0)
    assert torch.equal(modified2, modified) and bool(modified.any())
    # only zero rows: nothing to enforce
    y0, m0 = safety_projection(d, mu, torch.zeros(3, 7, dtype=F64))
    assert torch.equal(y0, d) and not bool(m0.any())


def test_qp_dual_solver_raises_instead_of_returning_an_unconverged_answer():
    gen = _gen(81)
    A = torch.randn(10, 7, generator=gen, dtype=F64)
    x = -3.0 * A.sum(0, keepdim=True)  # violates most rows: needs several iterations
    with pytest.raises(RuntimeError, match="did not converge"):
        shaping.SafetyQP(A, max_enum=0, max_iter=2).project(x)
    z, _ = shaping.SafetyQP(A, max_enum=0).project(x)
    np.testing.assert_allclose(z.numpy(), _exact_projection(x.numpy(), A.numpy()), atol=1e-12)


def test_qp_more_than_62_distinct_rows_is_refused():
    A = torch.randn(63, 7, generator=_gen(82), dtype=F64)
    with pytest.raises(ValueError, match="at most 62"):
        shaping.SafetyQP(A).project(-A.sum(0, keepdim=True))


def test_subset_masks():
    m = subset_masks(3)
    assert m.shape == (8, 3) and not m[0].any() and m[-1].all()
    assert len({tuple(r.tolist()) for r in m}) == 8


# ---------------------------------------------------------------- full pipeline


def _taxels(seed: int, forces: list[float]):
    gen = _gen(seed)
    k = len(forces)
    jn = torch.randn(k, 7, generator=gen, dtype=F64)
    d = torch.randn(8, 5, 7, generator=gen, dtype=F64)
    mu = 0.3 * torch.randn(5, 7, generator=gen, dtype=F64)
    return d, mu, jn, torch.tensor(forces, dtype=F64)


FORCES = [0.0, 1.0, 2.0, 5.0, 12.0, 15.0, 30.0, 0.5]  # taxels 3..6 active, 5 and 6 violating


def test_shape_perturbations_equals_composition():
    d, mu, jn, f = _taxels(70, FORCES)
    cfg = ShapingConfig()
    out = shape_perturbations(d, mu, jn, f, cfg)
    active = torch.tensor([0, 0, 0, 1, 1, 1, 1, 0], dtype=torch.bool)
    violating = torch.tensor([0, 0, 0, 0, 0, 1, 1, 0], dtype=torch.bool)
    assert torch.equal(out.active, active) and torch.equal(out.violating, violating)
    rho = torch.clamp(f[active] / cfg.f_sat, 0, 1)
    g_force, g_null = contact_projectors(jn[active], rho, cfg.eps)
    shaped = apply_shaping(shaping_matrix(g_force, g_null), d)
    ref, modified = safety_projection(shaped, mu, jn[violating])
    torch.testing.assert_close(out.delta, ref, atol=1e-12, rtol=0)
    assert torch.equal(out.modified, modified)
    assert float(((mu + out.delta) @ jn[violating].T).min()) >= -1e-9


@pytest.mark.parametrize("forces", [FORCES, [0.0] * 8, [50.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
def test_step_shaping_matrix_equals_the_batched_functions(forces):
    """The host-side per-step S equals weights -> projectors (masked) -> shaping matrix."""
    _, _, jn, f = _taxels(74, forces)
    cfg = ShapingConfig()
    active = f > cfg.f_min
    g_force, g_null = contact_projectors(jn, force_weights(f, cfg.f_sat), cfg.eps, mask=active)
    ref = shaping_matrix(g_force, g_null, cfg.sigma_force, cfg.sigma_null, cfg.sigma_min)
    S = step_shaping_matrix(jn, f, cfg)
    torch.testing.assert_close(S, ref, atol=1e-12, rtol=0)
    S32 = step_shaping_matrix(jn.float(), f.float(), cfg)
    assert S32.dtype == torch.float32
    torch.testing.assert_close(S32.double(), ref, atol=1e-6, rtol=0)


def test_shape_perturbations_ignores_inactive_taxels():
    d, mu, jn, f = _taxels(71, FORCES)
    out = shape_perturbations(d, mu, jn, f)
    jn2 = jn.clone()
    jn2[[0, 1, 2, 7]] = torch.randn(4, 7, dtype=F64)  # change only taxels below f_min
    torch.testing.assert_close(shape_perturbations(d, mu, jn2, f).delta, out.delta)


def test_shape_perturbations_switches():
    d, mu, jn, f = _taxels(72, FORCES)
    off = shape_perturbations(d, mu, jn, f, ShapingConfig(use_shaping=False, use_qp=False))
    assert torch.equal(off.delta, d) and not bool(off.modified.any())  # NoCaSa
    no_qp = shape_perturbations(d, mu, jn, f, ShapingConfig(use_qp=False))
    full = shape_perturbations(d, mu, jn, f)
    ref, _ = safety_projection(no_qp.delta, mu, jn[full.violating])
    torch.testing.assert_close(full.delta, ref)
    qp_only = shape_perturbations(d, mu, jn, f, ShapingConfig(use_shaping=False))
    torch.testing.assert_close(qp_only.delta, safety_projection(d, mu, jn[full.violating])[0])
    # no active contact: uniform scaling by sigma_null_eff and no projection
    none = shape_perturbations(d, mu, jn, torch.zeros_like(f))
    torch.testing.assert_close(none.delta, SN_EFF * d)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_shape_perturbations_dtype_device(device, dtype):
    d, mu, jn, f = _taxels(73, FORCES)
    out = shape_perturbations(d.to(device, dtype), mu.to(device, dtype), jn, f)  # jn, f on CPU
    assert out.delta.dtype == dtype and out.delta.device.type == device
    ref = shape_perturbations(d, mu, jn, f)
    atol = 1e-4 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(out.delta.cpu().double().numpy(), ref.delta.numpy(), atol=atol)


def test_shape_perturbations_rejects_non_finite():
    d, mu, jn, f = _taxels(74, FORCES)
    with pytest.raises(ValueError, match="forces"):
        shape_perturbations(d, mu, jn, f.index_fill(0, torch.tensor([2]), float("nan")))
    with pytest.raises(ValueError, match="Jn"):
        shape_perturbations(d, mu, jn.index_fill(0, torch.tensor([2]), float("inf")), f)
    with pytest.raises(ValueError, match="perturbations"):
        shape_perturbations(d.index_fill(0, torch.tensor([2]), float("nan")), mu, jn, f)
    with pytest.raises(ValueError):
        shape_perturbations(d, mu, jn, f[:-1])


def test_force_continuous_filter_grows_from_zero_at_f_min():
    """One contact: G_force = rho / (rho + eps_rel) n n^T with rho = sat((f - f_min) / (F_sat -
    f_min)), so S is continuous in the force (the paper's filter jumps at f_min)."""
    from tactic.planners.shaping import ShapingConfig, shaping_matrix_host

    rng = np.random.default_rng(0)
    jn = rng.normal(size=(1, 7)) * 0.3
    nhat = jn[0] / np.linalg.norm(jn[0])
    on = ShapingConfig(force_continuous=True, eps=1e-12)
    off = ShapingConfig(eps=1e-12)
    sf = np.hypot(on.sigma_force, on.sigma_min)
    sn = np.hypot(on.sigma_null, on.sigma_min)
    for f in (2.0, 2.001, 4.0, 10.0, 30.0):
        rho = np.clip((f - on.f_min) / (on.f_sat - on.f_min), 0, 1)
        g = rho / (rho + on.eps_rel)
        expected = sn * np.eye(7) + (sf - sn) * g * np.outer(nhat, nhat)
        np.testing.assert_allclose(shaping_matrix_host(jn, np.array([f]), on), expected, atol=1e-9)
    # continuity at f_min: just above it the new filter is ~ sn I; the paper's is a full jump
    just = np.array([2.0 + 1e-6])
    base = sn * np.eye(7)
    assert np.abs(shaping_matrix_host(jn, just, on) - base).max() < 1e-5
    assert np.abs(shaping_matrix_host(jn, just, off) - base).max() > 0.1
