"""Decoder heads psi_m on latents: binary per-taxel contact and joint state (sin/cos of q)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn


def mlp(
    d_in: int, hidden: Sequence[int], d_out: int, dropout: float | None = None
) -> nn.Sequential:
    """ReLU MLP ``d_in -> hidden[0] -> ... -> d_out`` (no output activation).

    Args:
        d_in, d_out: input and output widths.
        hidden: widths of the hidden layers, each followed by a ReLU.
        dropout: None: no dropout layers; a float p (0 included): ``Dropout(p)`` after each
            hidden ReLU. p = 0 still adds the (inactive) layers, which keeps the layer indices,
            hence the state-dict keys, of networks built with dropout.

    Examples:
        >>> mlp(4, (8, 8), 2)
        Sequential(
          (0): Linear(in_features=4, out_features=8, bias=True)
          (1): ReLU()
          (2): Linear(in_features=8, out_features=8, bias=True)
          (3): ReLU()
          (4): Linear(in_features=8, out_features=2, bias=True)
        )
        >>> [type(m).__name__ for m in mlp(4, (8,), 2, dropout=0.1)]
        ['Linear', 'ReLU', 'Dropout', 'Linear']
    """
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(d_in, h), nn.ReLU()]
        if dropout is not None:
            layers.append(nn.Dropout(dropout))
        d_in = h
    return nn.Sequential(*layers, nn.Linear(d_in, d_out))


def joints_to_sincos(q: Tensor) -> Tensor:
    """(..., n) rad -> (..., 2n): (sin q, cos q), the joint decoder's target."""
    return torch.cat([q.sin(), q.cos()], dim=-1)


def sincos_to_joints(x: Tensor) -> Tensor:
    """(..., 2n) (sin, cos) -> (..., n) rad in (-pi, pi]; unnormalised pairs are fine."""
    s, c = x.chunk(2, dim=-1)
    return torch.atan2(s, c)


def wrap_angle(x: Tensor) -> Tensor:
    """Angles to (-pi, pi]."""
    return torch.atan2(x.sin(), x.cos())


class ContactDecoder(nn.Module):
    """psi_force: latent (..., d_z) -> per-taxel contact logits (..., n_taxels).

    A 2-layer MLP (hidden [64, 32], ReLU); probabilities by sigmoid, trained with BCE against
    measured forces above f_min = 2 N.
    """

    def __init__(
        self,
        latent_dim: int,  # d_z
        n_taxels: int,  # N_s, taxels of the robot's skin
        hidden: Sequence[int] = (64, 32),  # psi_force hidden dims
    ) -> None:
        super().__init__()
        self.net = mlp(latent_dim, hidden, n_taxels)

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z)


class JointDecoder(nn.Module):
    """psi_q: latent (..., d_z) -> (sin q, cos q) (..., 2 n_dof), trained with an L2 loss."""

    def __init__(
        self,
        latent_dim: int,  # d_z
        n_dof: int,  # n, joints of the arm
        hidden: Sequence[int] = (128, 128),
    ) -> None:
        super().__init__()
        self.net = mlp(latent_dim, hidden, 2 * n_dof)

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z)
