"""Tests of tactic.planners.sampling against independent references (scipy, explicit loops)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline
from scipy.stats import kstest, qmc

from tactic.planners.sampling import (
    HaltonSplineNoise,
    NoiseConfig,
    ScrambledHalton,
    bspline_basis,
    first_primes,
    halton_gaussian,
    integrate_acceleration,
    smooth_knots,
    uniform_to_gaussian,
    with_mean_particle,
)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def test_first_primes():
    assert first_primes(10) == [2, 3, 5, 7, 11, 13, 17, 19, 23, 29]
    assert len(first_primes(200)) == 200 and first_primes(200)[-1] == 1223


def test_unscrambled_halton_matches_scipy():
    ours = ScrambledHalton(6, scramble=False).random(200).numpy()
    ref = qmc.Halton(6, scramble=False).random(200)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-15)


def test_halton_continues_and_resets():
    h = ScrambledHalton(5, seed=3)
    first = torch.cat([h.random(30), h.random(70)])
    h.reset()
    # same points; the last bits may differ with the batch split (digit sums regroup)
    torch.testing.assert_close(first, h.random(100), rtol=0, atol=1e-15)
    h.reset()
    assert torch.equal(first[:30], h.random(30))
    h.reset()
    assert torch.equal(h.random(100), ScrambledHalton(5, seed=3).random(100))


def test_scrambled_halton_seeded_and_low_discrepancy():
    a = ScrambledHalton(4, seed=1).random(256)
    b = ScrambledHalton(4, seed=1).random(256)
    c = ScrambledHalton(4, seed=2).random(256)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)
    assert float(a.min()) >= 0.0 and float(a.max()) < 1.0
    iid = np.random.default_rng(0).random((256, 4))
    assert qmc.discrepancy(a.numpy()) < 0.2 * qmc.discrepancy(iid)


def test_scrambling_keeps_stratification():
    """Digit scrambling permutes elementary intervals: b^m points fill each cell of width b^-m."""
    x = ScrambledHalton(3, seed=4).random(3**5)
    for j, (base, m) in enumerate([(2, 7), (3, 5)]):
        cells = torch.floor(x[: base**m, j] * base**m).long()
        assert torch.equal(cells.sort().values, torch.arange(base**m))


def test_halton_gaussian_marginals():
    z = halton_gaussian(4096, 28, seed=7)
    assert z.shape == (4096, 28) and z.dtype == torch.float64
    assert torch.equal(z, halton_gaussian(4096, 28, seed=7))
    assert not torch.allclose(z, halton_gaussian(4096, 28, seed=8))
    assert float(z.mean(0).abs().max()) < 0.02
    assert float((z.std(0) - 1).abs().max()) < 0.02
    for j in (0, 13, 27):  # low-discrepancy points fit the normal CDF far better than iid
        assert kstest(z[:, j].numpy(), "norm").statistic < 0.01


def test_uniform_to_gaussian_clips_endpoints():
    g = uniform_to_gaussian(torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64))
    assert torch.isfinite(g).all()
    assert g[1] == 0 and 4.5 < g[2] < 5
    torch.testing.assert_close(g[0], -g[2], rtol=1e-6, atol=0)


@pytest.mark.parametrize(("n_knots", "degree"), [(4, 3), (7, 3), (5, 2), (6, 1), (3, 0)])
def test_bspline_basis_matches_scipy_and_partition_of_unity(n_knots, degree):
    horizon = 13
    basis = bspline_basis(n_knots, horizon, degree)
    assert basis.shape == (horizon, n_knots)
    torch.testing.assert_close(basis.sum(-1), torch.ones(horizon, dtype=torch.float64))
    assert float(basis.min()) >= 0.0
    inner = np.linspace(0.0, 1.0, n_knots - degree + 1)
    knots = np.r_[np.zeros(degree), inner, np.ones(degree)]
    ref = BSpline.design_matrix(np.linspace(0.0, 1.0, horizon), knots, degree).toarray()
    np.testing.assert_allclose(basis.numpy(), ref, atol=1e-12)


def test_bspline_basis_rejects_too_few_knots():
    with pytest.raises(ValueError):
        bspline_basis(3, 8, degree=3)


def test_smoothing_lowers_jerk_at_equal_variance():
    horizon, n_knots = 30, 8
    basis = bspline_basis(n_knots, horizon)
    basis = basis / basis.norm(dim=-1, keepdim=True)  # unit variance at every step
    gen = torch.Generator().manual_seed(0)
    knots = torch.randn(4000, n_knots, 7, generator=gen, dtype=torch.float64)
    smooth = smooth_knots(basis, knots)  # (N, H, 7)
    white = torch.randn(4000, horizon, 7, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(smooth.var(0).mean(), white.var(0).mean(), atol=0.05, rtol=0)

    def jerk(x):
        return torch.diff(x, n=3, dim=1).square().mean()

    assert jerk(smooth) < 0.05 * jerk(white)  # white noise: E[(third diff)^2] = 20


def test_integration_matches_explicit_cumsum():
    eta = torch.randn(5, 9, 3, dtype=torch.float64)
    dt = 0.025
    ref = torch.zeros_like(eta)
    for i in range(eta.shape[1]):
        acc = torch.zeros(5, 3, dtype=torch.float64)
        for ell in range(i + 1):
            acc = acc + eta[:, ell]
        ref[:, i] = dt * acc
    torch.testing.assert_close(integrate_acceleration(eta, dt), ref)


def test_noise_pipeline_equals_composition_of_pure_functions():
    cfg = NoiseConfig(n_particles=16, horizon=8, n_dof=7, seed=5, dt=0.025)
    noise = HaltonSplineNoise(cfg)
    z = halton_gaussian(16, cfg.knots * 7, seed=5).view(16, cfg.knots, 7)
    basis = bspline_basis(cfg.knots, 8)
    basis = basis / basis.norm(dim=-1, keepdim=True)
    ref = integrate_acceleration(smooth_knots(basis, z), cfg.dt)
    torch.testing.assert_close(noise.unit_noise(dtype=torch.float64), ref)


def test_noise_variance_matches_analytic():
    cfg = NoiseConfig(n_particles=4096, horizon=8, n_dof=2, seed=1)
    delta = HaltonSplineNoise(cfg).sample(torch.tensor([1.0, 3.0], dtype=torch.float64))
    basis = bspline_basis(cfg.knots, cfg.horizon)
    basis = basis / basis.norm(dim=-1, keepdim=True)
    m = cfg.dt * torch.tril(torch.ones(8, 8, dtype=torch.float64)) @ basis
    var = (m @ m.T).diagonal()  # (H,), per unit acceleration std
    torch.testing.assert_close(delta.var(0)[:, 0], var, rtol=0.05, atol=0)
    torch.testing.assert_close(delta.var(0)[:, 1], 9 * var, rtol=0.05, atol=0)


def test_fixed_and_fresh_samples():
    fixed = HaltonSplineNoise(NoiseConfig(n_particles=8, seed=0, fixed_samples=True))
    assert torch.equal(fixed.sample(), fixed.sample())
    fresh = HaltonSplineNoise(NoiseConfig(n_particles=8, seed=0, fixed_samples=False))
    a, b = fresh.sample(), fresh.sample()
    assert not torch.allclose(a, b)
    again = HaltonSplineNoise(NoiseConfig(n_particles=8, seed=0, fixed_samples=False))
    assert torch.equal(again.sample(), a) and torch.equal(again.sample(), b)
    fresh.reset()
    assert torch.equal(fresh.sample(), a)
    other = HaltonSplineNoise(NoiseConfig(n_particles=8, seed=1, fixed_samples=True))
    assert not torch.allclose(other.sample(), fixed.sample())


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_scale_diag_and_cholesky(device, dtype):
    noise = HaltonSplineNoise(NoiseConfig(n_particles=32, horizon=6, n_dof=3))
    std = torch.tensor([0.5, 1.0, 2.0], device=device, dtype=dtype)
    out = noise.sample(std)
    assert out.shape == (32, 6, 3) and out.dtype == dtype and out.device.type == device
    unit = noise.unit_noise(device, dtype)
    torch.testing.assert_close(out, unit * std)
    torch.testing.assert_close(noise.sample(torch.diag(std)), out)
    chol = torch.tensor([[1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [-0.2, 0.3, 0.7]], dtype=dtype)
    chol = chol.to(device)
    torch.testing.assert_close(noise.sample(chol), torch.einsum("ij,nhj->nhi", chol, unit))
    assert noise.sample(2.0, device=device, dtype=dtype).dtype == dtype
    with pytest.raises(ValueError):
        noise.sample(torch.ones(4, device=device, dtype=dtype))


def test_mean_particle():
    delta = torch.randn(5, 4, 3)
    out = with_mean_particle(delta)
    assert torch.equal(out[0], torch.zeros(4, 3)) and torch.equal(out[1:], delta[1:])
    assert not torch.equal(delta[0], torch.zeros(4, 3))  # input untouched


def test_invalid_config():
    with pytest.raises(ValueError):
        HaltonSplineNoise(NoiseConfig(dt=0.0))
    with pytest.raises(ValueError):
        HaltonSplineNoise(NoiseConfig(n_knots=2, degree=3))
