"""A DINO-WM-style world model (Zhou et al., 2024) for the Granular task, on frozen DINOv2.

DINO-WM predicts the next frame's DINOv2 patch features from the past frames' features and
actions with a frame-causal ViT, trained by teacher forcing, and plans with CEM on the
distance of the predicted features to the goal image's. This module is that design, written
for this package as a specialisation of :class:`~tactic.models.vjepa_ac.VJEPA2AC` (the same
block-causal predictor, training loop, cached rollouts and checkpoint checks):

- **Encoder.** :class:`~tactic.models.dino.DinoEncoder` (DINOv2 via ``transformers``) instead
  of V-JEPA 2: P = (crop / patch)^2 patch tokens per frame, layer-normalised.
- **Conditioning.** DINO-WM concatenates an action embedding (and a proprioceptive one) to every
  patch feature of a frame; here the action embedding (mean commanded joint velocity over the
  frame's rows, normalised) and the state embedding ((sin q, cos q)) are *added* to every
  embedded patch token (``ACPredictor(cond="add")``; concatenation followed by the predictor's
  input projection is the same function class). No separate action/state tokens.
- **Attention.** Frame-causal: a frame's patch tokens see every token of the frames up to their
  own (DINO-WM's mask); rotary (time, row, column) positions.
- **Loss.** Teacher forcing over every frame of a window plus ``rollout_steps`` fed-back steps
  (``rollout_steps=0`` is DINO-WM's pure teacher forcing), L1 on latents (DINO-WM uses MSE).
- **Particle readout** (:class:`ParticleReadout`): DINO-WM decodes images; to score the Chamfer
  distance of a prediction this model reads a fixed number ``n_readout`` of particle positions
  straight off a frame's tokens (learned queries attending over the patch tokens, then an MLP
  to (x, y) in the base frame, z fixed at ``particle_height``). It is trained on the encoded
  *true* frames against the dataset's stored sphere centres (``keys.PARTICLES``, (N, 3) m per
  row), with the Chamfer distance (:func:`tactic.eval.metrics.chamfer_distance`, unsquared)
  as loss; its gradient does not reach the predictor. A predicted particle set is the readout
  of a predicted latent: ``model.particles(model.rollout(...)[:, -1])`` -> (N, K, 3).

Validation logs, beside V-JEPA 2-AC's latent terms, ``particle_chamfer`` (readout of true
frames vs true particles), ``rollout_chamfer`` (readout of the open-loop predictions vs the
true particles of those frames) and ``copy_chamfer`` (the last context frame's true particles
vs the later ones: the error of predicting that nothing moves).

Train with ``tactic fit --config configs/granular/dino_wm_cpu.yaml`` on a ``tactic collect
--task granular`` folder.

Examples:
    >>> import torch
    >>> from tactic.models.dino import DinoEncoder
    >>> from tactic.models.dino_wm import DinoWM
    >>> m = DinoWM(n_dof=7, encoder_config=dict(DinoEncoder.TINY), context=2, horizon=4,
    ...            **DinoWM.TINY).eval()
    >>> z = torch.randn(1, 2, m.tokens_per_frame, m.latent_dim)     # (1, c, P, d) context
    >>> q, a = torch.zeros(1, 2, 7), torch.zeros(1, 1, 7)
    >>> z_hat = m.rollout(z, q, a, torch.zeros(5, 3, 7), torch.zeros(5, 3, 7))
    >>> z_hat.shape, m.particles(z_hat[:, -1]).shape               # (N, H, P, d), (N, K, 3)
    (torch.Size([5, 3, 16, 32]), torch.Size([5, 8, 3]))
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.eval.metrics import chamfer_distance
from tactic.models.dino import DinoEncoder
from tactic.models.vjepa_ac import VJEPA2AC


class ParticleReadout(nn.Module):
    """Patch tokens of a frame -> a fixed-size particle set.

    ``n_points`` learned queries attend (one cross-attention layer) over the projected patch
    tokens (plus a learned embedding per patch position); an MLP maps each query to
    ``(x, y) = center + extent * tanh(.)`` m, and z is ``height``.

    Args:
        latent_dim: token width d. n_tokens: P. n_points: K. dim, heads: attention size.
        center, extent: (2,) m, the box the readout can place points in (base frame).
        height: m, z of every point (the spheres' centres on the table: their radius).
    """

    def __init__(
        self,
        latent_dim: int,
        n_tokens: int,
        n_points: int = 64,
        dim: int = 64,
        heads: int = 4,
        center: Sequence[float] = (0.52, 0.0),
        extent: Sequence[float] = (0.3, 0.3),
        height: float = 0.01,
    ) -> None:
        super().__init__()
        self.proj = nn.Linear(latent_dim, dim)
        self.pos = nn.Parameter(0.02 * torch.randn(n_tokens, dim))
        self.queries = nn.Parameter(torch.randn(n_points, dim))
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, 2))
        self.register_buffer("center", torch.tensor([float(v) for v in center]))
        self.register_buffer("extent", torch.tensor([float(v) for v in extent]))
        self.height = float(height)

    def forward(self, z: Tensor) -> Tensor:
        """(..., P, d) tokens -> (..., K, 3) particle positions, m."""
        lead = z.shape[:-2]
        x = self.proj(z.reshape(-1, *z.shape[-2:])) + self.pos  # (B, P, dim)
        q = self.queries.expand(x.shape[0], -1, -1)
        y, _ = self.attn(q, x, x, need_weights=False)
        y = self.norm(y + q)
        xy = self.center + self.extent * torch.tanh(self.mlp(y))  # (B, K, 2)
        h = xy.new_full((*xy.shape[:-1], 1), self.height)
        return torch.cat([xy, h], -1).reshape(*lead, -1, 3)


class DinoWM(VJEPA2AC):
    """Frozen DINOv2 + frame-causal action-conditioned predictor + particle readout.

    Every argument of :class:`~tactic.models.vjepa_ac.VJEPA2AC` (``encoder_config`` is a
    ``Dinov2Config`` dict, e.g. :attr:`DinoEncoder.SMALL`; ``encoder_path`` a DINOv2 folder in
    Hugging Face format), plus:

    Args (readout): n_readout (K points), readout_dim, readout_heads, readout_center and
        readout_extent ((2,) m, the box points can lie in), particle_height (m, their z),
        readout_weight (weight of the readout's Chamfer loss in ``loss``).
    """

    ENCODER = DinoEncoder
    CONDITIONING = "add"
    NON_ARCH = VJEPA2AC.NON_ARCH | {"readout_weight"}
    TINY: dict = dict(frame_stride=1, pred_dim=32, pred_depth=2, pred_heads=2, mlp_ratio=2.0,
                      n_readout=8, readout_dim=16, readout_heads=2)  # fmt: skip

    def __init__(
        self,
        # data (linked from the DataModule), encoder, predictor, loss: VJEPA2AC's arguments
        # (spelled out, not **kwargs: `tactic fit` links only the arguments a model names)
        action_mean: list[float] | None = None,
        action_std: list[float] | None = None,
        image_size: int | tuple[int, int] | None = None,
        context: int = 8,
        horizon: int = 16,
        n_dof: int | None = None,
        encoder_path: str | None = None,  # Hugging Face folder of a released DINOv2
        encoder_config: dict | None = None,  # Dinov2Config dict; filled in automatically
        encoder_seed: int = 0,
        crop_fraction: float = 224 / 256,  # Dinov2ImageProcessor: crop 224 of 256
        normalize_latents: bool = True,
        frame_stride: int = 4,
        context_frames: int | None = None,
        pred_dim: int = 128,
        pred_depth: int = 4,
        pred_heads: int = 4,
        mlp_ratio: float = 4.0,
        rollout_steps: int = 1,  # 0: DINO-WM's pure teacher forcing
        rollout_weight: float = 1.0,
        lr: float = 5e-4,
        weight_decay: float = 0.04,
        warmup_steps: int = 0,
        cosine: bool = False,
        # readout
        n_readout: int = 64,  # K, particles the readout places
        readout_dim: int = 64,
        readout_heads: int = 4,
        readout_center: tuple[float, float] = (0.52, 0.0),  # m, the Granular workspace centre
        readout_extent: tuple[float, float] = (0.3, 0.3),  # m, half-widths of its box
        particle_height: float = 0.01,  # m, z of the readout's points (the sphere radius)
        readout_weight: float = 1.0,  # weight of the readout's Chamfer loss (1/m)
    ) -> None:
        super().__init__(
            action_mean=action_mean, action_std=action_std, image_size=image_size,
            context=context, horizon=horizon, n_dof=n_dof, encoder_path=encoder_path,
            encoder_config=encoder_config, encoder_seed=encoder_seed,
            crop_fraction=crop_fraction, normalize_latents=normalize_latents,
            frame_stride=frame_stride, context_frames=context_frames, pred_dim=pred_dim,
            pred_depth=pred_depth, pred_heads=pred_heads, mlp_ratio=mlp_ratio,
            rollout_steps=rollout_steps, rollout_weight=rollout_weight, lr=lr,
            weight_decay=weight_decay, warmup_steps=warmup_steps, cosine=cosine,
        )  # fmt: skip
        self.hparams.update(readout_center=[float(v) for v in readout_center],
                            readout_extent=[float(v) for v in readout_extent])  # fmt: skip
        self.readout = ParticleReadout(
            self.latent_dim, self.tokens_per_frame, n_readout, readout_dim, readout_heads,
            readout_center, readout_extent, particle_height,
        )  # fmt: skip

    def particles(self, z: Tensor) -> Tensor:
        """Latents (..., P, d) -> the readout's particle sets (..., K, 3), m."""
        return self.readout(z)

    def frame_particles(self, batch: TensorDictBase) -> Tensor:
        """The stored sphere centres (B, F, N, 3) m at the rows :meth:`frames` takes."""
        if keys.PARTICLES not in batch.keys(True):
            raise KeyError(
                "the particle readout trains on the stored particle positions "
                f"{keys.PARTICLES}: the batch has none (not a granular dataset?)"
            )
        T = batch.batch_size[1]
        F_ = (T - 1) // self.frame_stride + 1
        rows = torch.arange(F_, device=batch.device) * self.frame_stride
        return batch.get(keys.PARTICLES)[:, rows].float()

    def readout_chamfer(self, z: Tensor, pts: Tensor) -> Tensor:
        """Mean Chamfer distance (m) of the readout of latents (..., P, d) to true particle
        sets (..., N, 3)."""
        pred = self.particles(z)
        return chamfer_distance(pred.reshape(-1, *pred.shape[-2:]),
                                pts.reshape(-1, *pts.shape[-2:])).mean()  # fmt: skip

    def losses(self, batch: TensorDictBase, horizon: int | None = None) -> dict[str, Tensor]:
        """The latent terms of :meth:`VJEPA2AC.latent_losses` plus the readout's Chamfer loss
        on the true frames (``particle_chamfer``); with ``horizon`` (validation) also the
        readout Chamfer of the open-loop predictions and of copying the last context frame."""
        z, q, a = self.frames(batch)
        pts = self.frame_particles(batch)
        out = self.latent_losses(z, q, a, horizon=horizon)
        ch = self.readout_chamfer(z, pts)
        out["particle_chamfer"] = ch
        out["loss"] = out["loss"] + self.hparams.readout_weight * ch
        if horizon is not None:
            F_ = z.shape[1]
            c = min(self.context_frames, F_ - 1)
            R = min(horizon, F_ - c)
            z_hat = self.open_loop(z[:, :c], q, a, R)
            out["rollout_chamfer"] = self.readout_chamfer(z_hat, pts[:, c : c + R])
            last = pts[:, c - 1 : c].expand(-1, R, -1, -1)
            truth = pts[:, c : c + R].flatten(0, 1)
            out["copy_chamfer"] = chamfer_distance(last.flatten(0, 1), truth).mean()
        return out
