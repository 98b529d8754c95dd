"""STORM-style smooth noise for MPPI: scrambled Halton -> Gaussian -> B-spline -> integration.

The paper (Sec. "Contact-Aware Action Sampling") uses STORM's sampler as an auxiliary source of
smooth joint-*acceleration* noise ``eta`` and integrates it over the horizon into joint-*velocity*
perturbations,

    delta_{t+i} = dt * sum_{l <= i} eta_{t+l},

which the planner adds to its nominal velocity sequence ``mu``. Everything here is a linear map of
a fixed set of quasi-random numbers, so the whole pipeline is

    z      = ndtri(halton)             # (N, n_knots * n_dof), standard Gaussians
    eta    = B @ z.view(N, n_knots, n_dof)   # (N, H, n_dof), one batched matmul
    delta  = dt * cumsum(eta, time)    # (N, H, n_dof)
    delta  = delta @ L.T               # per-dof std (diag) or Cholesky factor L

Special particles (convention shared with the planner): row 0 of a perturbation batch is the
*mean particle* and carries zero perturbation (:func:`with_mean_particle`); the planner may
overwrite further leading rows (e.g. row 1 with the shifted previous best sequence). This module
only provides the zero row.

Examples:
    >>> noise = HaltonSplineNoise(NoiseConfig(n_particles=100, horizon=8, n_dof=7, seed=0))
    >>> delta = noise.sample(torch.full((7,), 0.5))
    >>> delta.shape
    torch.Size([100, 8, 7])
    >>> bool(torch.equal(delta, noise.sample(torch.full((7,), 0.5))))  # fixed_samples=True
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "HaltonSplineNoise",
    "NoiseConfig",
    "ScrambledHalton",
    "bspline_basis",
    "first_primes",
    "halton_gaussian",
    "integrate_acceleration",
    "smooth_knots",
    "uniform_to_gaussian",
    "with_mean_particle",
]

_DIGITS = 53  # digit positions kept per base (a float64 mantissa in base 2; extra ones vanish)


def first_primes(n: int) -> list[int]:
    """The first ``n`` primes (the Halton bases), e.g. ``first_primes(4) == [2, 3, 5, 7]``."""
    if n <= 0:
        return []
    # upper bound on the n-th prime (Rosser): n (ln n + ln ln n) for n >= 6
    limit = 15 if n < 6 else int(n * (math.log(n) + math.log(math.log(n)))) + 1
    sieve = torch.ones(limit + 1, dtype=torch.bool)
    sieve[:2] = False
    for p in range(2, int(limit**0.5) + 1):
        if sieve[p]:
            sieve[p * p :: p] = False
    return sieve.nonzero().flatten()[:n].tolist()


class ScrambledHalton:
    """Halton sequence with random linear digit scrambling.

    Digit ``k`` of dimension ``j`` (base ``b``, a prime) is mapped by the permutation
    ``digit -> (a_jk * digit + c_jk) mod b`` with random ``a_jk in [1, b)``, ``c_jk in [0, b)``
    (Matousek's random linear scrambling with a diagonal matrix; in base 2 a random digit flip).
    It keeps the low discrepancy, breaks the correlations between high Halton dimensions and
    needs only two (d, 53) integer tables.

    Deterministic for a ``seed``; successive :meth:`random` calls continue the sequence (like
    ``scipy.stats.qmc.Halton``), :meth:`reset` restarts it. With ``scramble=False`` it is the
    plain radical-inverse sequence starting at index 0 (the first point is the origin).

    Args:
        dim: number of dimensions ``d`` (one prime base each).
        seed: seed of the digit scrambling.
        scramble: apply the digit scrambling.
    """

    def __init__(self, dim: int, seed: int = 0, scramble: bool = True) -> None:
        if dim < 1:
            raise ValueError(f"Halton dimension must be >= 1, got {dim}")
        self.dim = dim
        self.seed = seed
        self.scramble = scramble
        self.index = 0
        bases = torch.tensor(first_primes(dim), dtype=torch.int64)[:, None]  # (d, 1)
        self._bases = bases[:, 0]  # (d,)
        # weight of digit k in base b: b^-(k+1)  -> (d, D)
        k = torch.arange(1, _DIGITS + 1, dtype=torch.float64)
        self._weights = bases.to(torch.float64) ** (-k)
        gen = torch.Generator().manual_seed(seed)
        u_a, u_c = torch.rand(2, dim, _DIGITS, generator=gen, dtype=torch.float64)
        if scramble:
            self._mul = 1 + (u_a * (bases - 1)).long()  # (d, D) in [1, b)
            self._add = (u_c * bases).long()  # (d, D) in [0, b)
        else:
            self._mul = torch.ones(dim, _DIGITS, dtype=torch.int64)
            self._add = torch.zeros(dim, _DIGITS, dtype=torch.int64)
        # tail[:, k] = sum_{k' >= k} c_k' b^-(k'+1): the value of all-zero digits from k on
        tail = (self._add.to(torch.float64) * self._weights).flip(-1).cumsum(-1).flip(-1)
        self._tail = torch.cat([tail, torch.zeros(dim, 1, dtype=torch.float64)], dim=-1)

    def reset(self) -> None:
        """Restart the sequence at index 0 (same scrambling)."""
        self.index = 0

    def random(self, n: int) -> Tensor:
        """The next ``n`` points in [0, 1)^d as float64 on the CPU.

        Returns:
            (n, d) float64 tensor.
        """
        idx = torch.arange(self.index, self.index + n, dtype=torch.int64)[:, None]  # (n, 1)
        self.index += n
        if n <= 0:
            return torch.zeros(0, self.dim, dtype=torch.float64)
        q = idx.expand(n, self.dim)  # (n, d)
        # base 2 needs the most digits; higher digit positions are 0 for every point here
        n_digits = min(_DIGITS, max(1, int(idx.max()).bit_length()))
        out = self._tail[:, n_digits].expand(n, self.dim).clone()  # (n, d)
        for k in range(n_digits):  # digit positions; vectorised over points and dims
            digit = (self._mul[:, k] * (q % self._bases) + self._add[:, k]) % self._bases
            out += digit.to(torch.float64) * self._weights[:, k]
            q = q // self._bases
        return out


def uniform_to_gaussian(u: Tensor, clip: float = 1e-6) -> Tensor:
    """Map uniforms in [0, 1] to standard Gaussians by the inverse normal CDF.

    Values are first clipped to ``[clip, 1 - clip]`` so 0 and 1 do not map to -inf / inf
    (``clip=1e-6`` bounds samples to about +-4.75 sigma).

    Args:
        u: (...) uniforms.

    Returns:
        (...) Gaussians, same dtype and device as ``u``.
    """
    return torch.special.ndtri(u.clamp(clip, 1.0 - clip))


def halton_gaussian(
    n: int,
    dim: int,
    seed: int = 0,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float64,
) -> Tensor:
    """First ``n`` points of a seeded scrambled Halton sequence mapped to N(0, I).

    Returns:
        (n, dim) tensor on ``device`` with ``dtype``.
    """
    u = ScrambledHalton(dim, seed).random(n)
    return uniform_to_gaussian(u).to(device=device, dtype=dtype)


def bspline_basis(
    n_knots: int,
    horizon: int,
    degree: int = 3,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float64,
) -> Tensor:
    """Clamped uniform B-spline basis evaluated at ``horizon`` equally spaced parameters.

    The ``n_knots`` control points sit on a clamped knot vector over [0, 1] and the curve is
    evaluated at ``u_i = i / (H - 1)``, so the first and last horizon steps equal the first and
    last control points. Rows are a partition of unity (non-negative, sum to 1).
    Computed once by the Cox-de Boor recursion (not in the hot path).

    Args:
        n_knots: number of control points, ``>= degree + 1``.
        horizon: number of evaluation points ``H``.
        degree: spline degree (3 = cubic).

    Returns:
        B: (H, n_knots) so that ``eta = B @ knots`` maps (..., n_knots, n_dof) -> (..., H, n_dof).
    """
    if degree < 0 or horizon < 1 or n_knots < degree + 1:
        raise ValueError(
            f"need degree >= 0, horizon >= 1 and n_knots >= degree + 1; got degree={degree}, "
            f"horizon={horizon}, n_knots={n_knots}"
        )
    p, m = degree, n_knots
    f64 = torch.float64
    inner = torch.linspace(0.0, 1.0, m - p + 1, dtype=f64)
    knots = torch.cat([torch.zeros(p, dtype=f64), inner, torch.ones(p, dtype=f64)])  # (m + p + 1,)
    u = torch.linspace(0.0, 1.0, horizon, dtype=f64) if horizon > 1 else torch.zeros(1, dtype=f64)
    u = u[:, None]  # (H, 1)
    # degree 0: indicator of [t_i, t_{i+1}); u == 1 belongs to the last non-empty span (index m-1)
    basis = ((knots[:-1] <= u) & (u < knots[1:])).to(f64)  # (H, m + p)
    basis[u[:, 0] >= 1.0, :] = 0.0
    basis[u[:, 0] >= 1.0, m - 1] = 1.0
    for k in range(1, p + 1):
        n_b = knots.numel() - k - 1
        t_i, t_ik = knots[:n_b], knots[k : k + n_b]
        t_i1, t_ik1 = knots[1 : n_b + 1], knots[k + 1 : k + 1 + n_b]
        d_left, d_right = t_ik - t_i, t_ik1 - t_i1
        left = torch.where(d_left > 0, (u - t_i) / d_left.clamp_min(1e-300), 0.0)
        right = torch.where(d_right > 0, (t_ik1 - u) / d_right.clamp_min(1e-300), 0.0)
        basis = left * basis[:, :n_b] + right * basis[:, 1 : n_b + 1]
    return basis.to(device=device, dtype=dtype)  # (H, m)


def smooth_knots(basis: Tensor, knots: Tensor) -> Tensor:
    """Evaluate splines for a whole batch of control points in one matmul.

    Args:
        basis: (H, n_knots) from :func:`bspline_basis`.
        knots: (..., n_knots, n_dof) control points.

    Returns:
        (..., H, n_dof) smoothed noise ``eta``.
    """
    return torch.matmul(basis.to(knots), knots)


def integrate_acceleration(eta: Tensor, dt: float, dim: int = -2) -> Tensor:
    """Integrate acceleration noise into velocity perturbations.

    ``delta_i = dt * sum_{l <= i} eta_l`` (a cumulative sum over the time dimension).

    Args:
        eta: (..., H, n_dof) acceleration noise in rad/s^2.
        dt: time step in seconds.
        dim: the time dimension.

    Returns:
        (..., H, n_dof) velocity perturbations in rad/s.
    """
    return dt * torch.cumsum(eta, dim=dim)


def with_mean_particle(delta: Tensor) -> Tensor:
    """Copy of ``delta`` whose first particle (row 0) is zero, i.e. samples the mean itself.

    Args:
        delta: (N, ...) perturbations.

    Returns:
        (N, ...) perturbations with ``out[0] == 0``.
    """
    out = delta.clone()
    out[0] = 0.0
    return out


@dataclass
class NoiseConfig:
    """Configuration of :class:`HaltonSplineNoise` (defaults: the paper's hyper-parameter table)."""

    n_particles: int = 100  # N, MPPI particles
    horizon: int = 8  # H, MPC horizon
    n_dof: int = 7  # n, arm degrees of freedom
    # number of spline control points; None: max(degree + 1, horizon // 4) (STORM's knot_scale 4)
    n_knots: int | None = None
    degree: int = 3  # B-spline degree (STORM: cubic)
    dt: float = 0.025  # Delta t, MPC time step in seconds
    seed: int = 0  # seed of the Halton scrambling
    fixed_samples: bool = True  # STORM: draw the noise once and reuse it at every MPC step
    # rescale each spline step to unit variance, so ``scale`` is the acceleration-noise std
    unit_variance: bool = True

    @property
    def knots(self) -> int:
        """The effective number of control points."""
        if self.n_knots is not None:
            return self.n_knots
        return max(self.degree + 1, self.horizon // 4)


class HaltonSplineNoise:
    """Stateful source of smooth joint-velocity perturbations (N, H, n_dof).

    Holds the Halton generator and the precomputed smoothing matrix ``dt * C @ B`` (C the
    cumulative-sum matrix), so a draw is one quasi-random batch plus one batched matmul.
    With ``fixed_samples`` the unit-scale noise is drawn once and cached (per device/dtype);
    otherwise every call continues the Halton sequence.

    Args:
        cfg: the noise configuration.
    """

    def __init__(self, cfg: NoiseConfig | None = None) -> None:
        self.cfg = cfg = cfg if cfg is not None else NoiseConfig()
        if cfg.n_particles < 1 or cfg.n_dof < 1 or cfg.dt <= 0:
            raise ValueError(f"invalid noise configuration: {cfg}")
        basis = bspline_basis(cfg.knots, cfg.horizon, cfg.degree)  # (H, n_knots) float64
        if cfg.unit_variance:
            basis = basis / basis.norm(dim=-1, keepdim=True)
        self.basis = basis  # (H, n_knots), eta = basis @ z
        cumsum = torch.tril(torch.ones(cfg.horizon, cfg.horizon, dtype=torch.float64))
        self.map = cfg.dt * cumsum @ basis  # (H, n_knots), delta = map @ z
        self.halton = ScrambledHalton(cfg.knots * cfg.n_dof, cfg.seed)
        self._fixed: dict[tuple[torch.device, torch.dtype], Tensor] = {}

    def reset(self) -> None:
        """Restart the Halton sequence and drop cached noise."""
        self.halton.reset()
        self._fixed.clear()

    def _draw(self) -> Tensor:
        c = self.cfg
        z = uniform_to_gaussian(self.halton.random(c.n_particles))  # (N, n_knots * n_dof)
        return self.map @ z.view(c.n_particles, c.knots, c.n_dof)  # (N, H, n_dof) float64

    def unit_noise(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> Tensor:
        """Perturbations for unit acceleration std, (N, H, n_dof)."""
        device = torch.device(device if device is not None else "cpu")
        dtype = dtype if dtype is not None else torch.get_default_dtype()
        if not self.cfg.fixed_samples:
            return self._draw().to(device=device, dtype=dtype)
        key = (device, dtype)
        if key not in self._fixed:
            base = next(iter(self._fixed.values()), None)
            base = self._draw() if base is None else base
            self._fixed[key] = base.to(device=device, dtype=dtype)
        return self._fixed[key]

    def sample(
        self,
        scale: Tensor | float = 1.0,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> Tensor:
        """Draw joint-velocity perturbations.

        Args:
            scale: acceleration-noise std in rad/s^2: a float, an (n_dof,) per-dof std, or an
                (n_dof, n_dof) factor ``F`` of the covariance ``F F^T`` (noise becomes
                ``F z``), such as its Cholesky factor; the draw is linear in ``F``, so a
                planner folds a constant shaping matrix ``S`` in as ``F = S L``. A tensor
                fixes the output device and dtype.
            device: output device when ``scale`` is not a tensor (default CPU).
            dtype: output dtype when ``scale`` is not a tensor (default: torch default).

        Returns:
            (N, H, n_dof) perturbations in rad/s (row 0 is *not* zeroed; see
            :func:`with_mean_particle`).
        """
        if not isinstance(scale, Tensor):
            return self.unit_noise(device, dtype) * float(scale)
        unit = self.unit_noise(scale.device, scale.dtype)
        n = self.cfg.n_dof
        if scale.shape == (n,) or scale.ndim == 0:
            return unit * scale
        if scale.shape == (n, n):  # one flat GEMM (several times faster than a 3-D matmul)
            return (unit.reshape(-1, n) @ scale.mT).view(unit.shape)
        raise ValueError(f"scale must be a float, ({n},) or ({n}, {n}); got {tuple(scale.shape)}")
