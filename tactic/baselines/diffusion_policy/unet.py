"""The conditional 1-D temporal U-Net noise predictor of Diffusion Policy (Chi et al., 2023).

The network maps a noisy action chunk ``x_k`` (B, T_p, n) and the diffusion step ``k`` to
the predicted noise (B, T_p, n), conditioned on a global vector ``c`` (B, d_c) (the encoded
observation history and goal). Time runs along the convolution axis; every residual block
modulates its features with FiLM, ``h <- gamma(c') * h + beta(c')``, where ``c'`` is the
diffusion-step embedding concatenated with ``c``. Three resolution levels: two residual
blocks per level, stride-2 convolutions down and transposed convolutions up, skip connections
between matching levels, two residual blocks in the middle. ``T_p`` must be divisible by
``2 ** (levels - 1)``.

Examples:
    >>> import torch
    >>> net = ConditionalUnet1D(action_dim=7, cond_dim=10, down_dims=(16, 32), step_dim=8)
    >>> net(torch.zeros(2, 8, 7), torch.tensor([0, 5]), torch.zeros(2, 10)).shape
    torch.Size([2, 8, 7])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn


def sinusoidal_embedding(k: Tensor, dim: int) -> Tensor:
    """Transformer-style sinusoidal embedding of diffusion steps ``k`` (B,) -> (B, dim).

    Half the channels are ``sin(k w_i)``, half ``cos(k w_i)``, with frequencies
    ``w_i = 10000^(-i / (dim/2 - 1))``.
    """
    half = dim // 2
    w = torch.exp(-math.log(10000.0) * torch.arange(half, device=k.device) / max(half - 1, 1))
    arg = k.to(torch.float32)[:, None] * w[None]
    return torch.cat([arg.sin(), arg.cos()], dim=-1)


class ConvBlock1d(nn.Module):
    """Conv1d -> GroupNorm -> Mish on (B, C, T), length kept (odd ``kernel_size``)."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, groups: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(groups, c_out),
            nn.Mish(),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class FiLMResidualBlock1d(nn.Module):
    """Two conv blocks with FiLM between them and a residual path: (B, C_in, T) -> (B, C_out, T).

    The conditioning vector (B, d_cond) gives a per-channel scale and bias applied after the
    first conv block (Mish, then a linear layer of 2 C_out outputs).
    """

    def __init__(
        self, c_in: int, c_out: int, cond_dim: int, kernel_size: int = 5, groups: int = 8
    ) -> None:
        super().__init__()
        self.first = ConvBlock1d(c_in, c_out, kernel_size, groups)
        self.second = ConvBlock1d(c_out, c_out, kernel_size, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        scale, bias = self.film(cond)[..., None].chunk(2, dim=1)  # (B, C_out, 1) each
        h = self.first(x) * scale + bias
        return self.second(h) + self.skip(x)


class ConditionalUnet1D(nn.Module):
    """epsilon_theta(x_k, k, c): the noise predictor over action chunks.

    Args:
        action_dim: n, action size per step.
        cond_dim: d_c, size of the global conditioning vector (observation features).
        down_dims: channels per resolution level (the original: 256/512/1024 low-dim,
            512/1024/2048 with images).
        step_dim: width of the diffusion-step embedding (original 128 to 256).
        kernel_size: temporal kernel (original 5).
        groups: GroupNorm groups (original 8).
    """

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        down_dims: Sequence[int] = (64, 128, 256),
        step_dim: int = 64,
        kernel_size: int = 5,
        groups: int = 8,
    ) -> None:
        super().__init__()
        dims = [action_dim, *down_dims]
        self.step_dim = step_dim
        self.levels = len(down_dims)
        self.step_mlp = nn.Sequential(
            nn.Linear(step_dim, 4 * step_dim), nn.Mish(), nn.Linear(4 * step_dim, step_dim)
        )
        c = step_dim + cond_dim
        pairs = list(zip(dims[:-1], dims[1:], strict=True))

        def block(a: int, b: int) -> FiLMResidualBlock1d:
            return FiLMResidualBlock1d(a, b, c, kernel_size, groups)

        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(pairs):
            last = i == len(pairs) - 1
            sample = nn.Identity() if last else nn.Conv1d(b, b, 3, stride=2, padding=1)
            self.down.append(nn.ModuleList([block(a, b), block(b, b), sample]))
        mid = dims[-1]
        self.mid = nn.ModuleList([block(mid, mid), block(mid, mid)])
        self.up = nn.ModuleList()
        for a, b in reversed(pairs[1:]):
            # input: the deeper level's output (b channels) concatenated with the skip (b)
            up = nn.ConvTranspose1d(a, a, 4, stride=2, padding=1)
            self.up.append(nn.ModuleList([block(2 * b, a), block(a, a), up]))
        self.final = nn.Sequential(
            ConvBlock1d(down_dims[0], down_dims[0], kernel_size, groups),
            nn.Conv1d(down_dims[0], action_dim, 1),
        )

    def forward(self, x: Tensor, k: Tensor, cond: Tensor) -> Tensor:
        """Noisy chunk ``x`` (B, T_p, n), steps ``k`` (B,) or (), ``cond`` (B, d_c) ->
        predicted noise (B, T_p, n)."""
        t_p = x.shape[1]
        if t_p % (2 ** (self.levels - 1)):
            raise ValueError(
                f"chunk length {t_p} is not divisible by 2^{self.levels - 1} (the U-Net's "
                f"{self.levels} levels halve it {self.levels - 1} times)"
            )
        k = torch.as_tensor(k, device=x.device).reshape(-1).expand(x.shape[0])
        c = torch.cat([self.step_mlp(sinusoidal_embedding(k, self.step_dim)), cond], dim=-1)
        h = x.transpose(1, 2)  # (B, n, T_p): time along the convolution axis
        skips = []
        for first, second, down in self.down:
            h = second(first(h, c), c)
            skips.append(h)
            h = down(h)
        for b in self.mid:
            h = b(h, c)
        for first, second, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(second(first(h, c), c))
        return self.final(h).transpose(1, 2)
