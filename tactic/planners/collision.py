"""Learned self-collision cost for the MPPI planner (paper App. E, "Self-collision").

Following STORM, a small MLP maps a joint configuration to the arm's minimum signed distance
to itself, so the planner can score thousands of (N, H, 7) rollout states in one batched
forward pass instead of running a collision checker per state. This module holds the network,
its cost and its loader; the MuJoCo labels and the training are in
:mod:`tactic.models.self_collision`.

Model: inputs ``(sin q, cos q)`` (14-D, continuous joints wrap), three hidden layers of 128
SiLU units, output the signed distance in metres (regression on targets clipped to
``[-0.05, 0.1]`` m). Regression rather than a collision logit gives the planner a graded
clearance it can keep a margin from, and the collision decision is ``distance < 0``.

Examples:
    >>> net = load_self_collision()
    >>> q = torch.zeros(100, 8, 7)
    >>> net(q).shape, self_collision_cost(net, q).shape
    (torch.Size([100, 8]), torch.Size([100, 8]))
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from tactic.checkpoints import SHIPPED, resolve_checkpoint
from tactic.pretrained import PretrainedMixin
from tactic.robots import DEFAULT_ROBOT

CHECKPOINT_VERSION = 1  # bump when the checkpoint layout or the feature spec changes
FEATURES = "sincos"  # network input: (sin q, cos q), joint order of ``Robot.joint_names``
TRAIN_COMMAND = "python scripts/train_self_collision.py"


def checkpoint_role(robot: str) -> str:
    """The :func:`~tactic.checkpoints.resolve_checkpoint` role of ``robot``'s weights."""
    return f"self_collision_{robot}"


@dataclass(frozen=True)
class SelfCollisionConfig:
    """Architecture of :class:`SelfCollisionNet` (stored in the checkpoint)."""

    n_joints: int = 7
    hidden: int = 128  # units per hidden layer
    layers: int = 3  # hidden layers
    out_scale: float = 0.05  # m per unit of the last layer's output (targets are ~0.1 m)


class SelfCollisionNet(PretrainedMixin, nn.Module):
    """MLP ``q -> minimum signed self-distance``, m.

    ``forward`` takes (..., n) joint positions on the net's device in any float dtype; the
    features are computed in the net's dtype and the result is returned in the input's dtype.
    """

    config_class = SelfCollisionConfig  # save_pretrained / from_pretrained rebuild from it

    def __init__(self, config: SelfCollisionConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or SelfCollisionConfig()
        dims = [2 * config.n_joints] + [config.hidden] * config.layers
        blocks: list[nn.Module] = []
        for d_in, d_out in zip(dims[:-1], dims[1:], strict=True):
            blocks += [nn.Linear(d_in, d_out), nn.SiLU()]
        self.mlp = nn.Sequential(*blocks, nn.Linear(dims[-1], 1))

    @staticmethod
    def features(q: torch.Tensor) -> torch.Tensor:
        """(..., n) joint positions -> (..., 2n) features ``(sin q, cos q)``."""
        return torch.cat([torch.sin(q), torch.cos(q)], dim=-1)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """(..., n) joint positions, rad -> (...,) predicted signed distance, m."""
        if q.shape[-1] != self.config.n_joints:
            raise ValueError(f"q must end with {self.config.n_joints} joints, got {tuple(q.shape)}")
        w = self.mlp[0].weight
        out = self.mlp(self.features(q.to(w.dtype)))[..., 0] * self.config.out_scale
        return out.to(q.dtype)


def self_collision_cost(
    net: SelfCollisionNet, q: torch.Tensor, margin: float = 0.02, weight: float = 1.0
) -> torch.Tensor:
    """Hinge cost ``weight * relu(margin - d_hat(q))`` (...,) on the predicted distance, m.

    Zero while the predicted clearance exceeds ``margin`` (m), then growing linearly by 1 per
    metre of missing clearance, so predicted penetration costs more the deeper it is.

    Args:
        net: the trained self-collision network.
        q: (..., n) joint positions, rad.
    """
    with torch.no_grad():
        return weight * torch.relu(margin - net(q))


def load_self_collision(
    path: str | Path | None = None, robot: str = DEFAULT_ROBOT
) -> SelfCollisionNet:
    """Load trained weights: ``path``, or the shipped ones of ``robot``.

    The shipped file is found by :func:`~tactic.checkpoints.resolve_checkpoint` (role
    ``self_collision_<robot>``: ``$TACTIC_CHECKPOINTS``, then the source checkout's
    ``checkpoints/``). The net comes back on the CPU in float32, in eval mode; its checkpoint
    dict (data size, metrics, ...) is attached as ``net.checkpoint_info``.

    Raises:
        FileNotFoundError: no checkpoint at ``path`` or none shipped (says how to train one).
        ValueError: the checkpoint is empty, or has another format version, robot or
            feature spec.
    """
    role = checkpoint_role(robot)
    train = f"train one with `{TRAIN_COMMAND} --robot {robot} --out <file>`"
    if path is None and role not in SHIPPED:
        raise FileNotFoundError(f"no self-collision checkpoint is shipped for {robot!r}; {train}")
    try:
        path = resolve_checkpoint(path, role)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{err}; {train}") from None
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise ValueError(
            f"{path}: checkpoint format version {ckpt.get('version')!r}, this code reads "
            f"version {CHECKPOINT_VERSION}; retrain with `{TRAIN_COMMAND}`"
        )
    if ckpt.get("robot") != robot:
        raise ValueError(f"{path}: checkpoint is for robot {ckpt.get('robot')!r}, not {robot!r}")
    if ckpt["features"]["type"] != FEATURES:
        raise ValueError(f"{path}: unknown feature spec {ckpt['features']['type']!r}")
    net = SelfCollisionNet(SelfCollisionConfig(**ckpt["config"]))
    net.load_state_dict(ckpt["state_dict"])
    net.eval()
    net.checkpoint_info = {k: v for k, v in ckpt.items() if k != "state_dict"}
    return net
