"""An action-conditioned predictor in the style of V-JEPA 2-AC, on a frozen V-JEPA 2 encoder.

V-JEPA 2-AC (Assran et al., 2025, Sec. 3) post-trains a predictor on robot trajectories while
the video encoder stays frozen. This module follows that design, written for this package:

- **Frames.** A stored episode's rows (40 Hz) are subsampled every ``frame_stride`` rows; each
  frame's RGB image is encoded on its own by :class:`~tactic.models.vjepa.VJEPA2Encoder` into
  P = (crop / patch)^2 patch tokens z_k (P, d), layer-normalised per token.
- **Tokens.** Per frame k the predictor sees one action token (the mean commanded joint
  velocity over the frame's rows, a_k, normalised with the dataset's action statistics), one
  state token (the joint state s_k = (sin q_k, cos q_k), our analogue of V-JEPA 2-AC's
  end-effector state: our actions are joint velocities) and the P patch tokens, each linearly
  embedded; sequences interleave them frame by frame: ``[a_0, s_0, z_0, a_1, s_1, z_1, ...]``.
- **Block-causal attention.** A token of frame k attends to every token of frames <= k (all
  tokens of one frame see each other). Positions are rotary: (time, row, column) for patch
  tokens, time only for the action and state tokens. The output at frame k's patch tokens,
  normalised and projected back to the encoder width, is the prediction of z_{k+1}.
- **Loss** (L1 on latents, as V-JEPA 2-AC): teacher forcing over every frame of a window,
  ``mean |P(z_<=k, a_<=k, s_<=k) - z_{k+1}|``, plus a rollout term: from the first
  ``context_frames`` encoded frames the predictor feeds ``rollout_steps`` of its own
  predictions back and is scored against the encoded frames (mean over the rolled steps).

Train with ``tactic fit --config configs/reach/vjepa_ac_cpu.yaml``: the action statistics,
the image size and the window's rows (L = ``context``, H = ``horizon``) are linked from the
:class:`~tactic.data.datamodule.EpisodeDataModule`; a window of T = L + H rows holds
``(T - 1) // frame_stride + 1`` frames.

Planner-side API: :meth:`VJEPA2AC.encode_frames` (uint8 RGB -> (..., P, d)) and
:meth:`VJEPA2AC.rollout` (context latents, states and actions plus N candidate frame-action
sequences and their joint states -> (N, H, P, d)); :mod:`tactic.planners.vjepa` wraps both
into a :class:`~tactic.planners.interfaces.LatentRolloutModel`.

Examples:
    >>> import torch
    >>> from tactic.models.vjepa import VJEPA2Encoder
    >>> from tactic.models.vjepa_ac import VJEPA2AC
    >>> m = VJEPA2AC(n_dof=7, encoder_config=dict(VJEPA2Encoder.TINY), **VJEPA2AC.TINY).eval()
    >>> z = torch.randn(1, 2, m.tokens_per_frame, m.latent_dim)     # (1, c, P, d) context
    >>> q, a = torch.zeros(1, 2, 7), torch.zeros(1, 1, 7)           # states, executed actions
    >>> u = torch.zeros(5, 3, 7)                                    # (N, H, n) rad/s
    >>> m.rollout(z, q, a, u, torch.zeros(5, 3, 7)).shape           # (N, H, P, d)
    torch.Size([5, 3, 4, 32])
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.models.heads import joints_to_sincos
from tactic.models.predictor import infer_size
from tactic.models.vjepa import PROCESSOR_CROP_FRACTION, VJEPA2Encoder
from tactic.models.world_model import check_checkpoint, load_checked
from tactic.pretrained import PretrainedMixin

log = logging.getLogger(__name__)

# hyper-parameters that do not change the module structure; the rest must match on load
_NON_ARCH = {
    "action_mean", "action_std", "image_size", "context", "horizon", "encoder_path",
    "crop_fraction", "rollout_steps", "rollout_weight", "lr", "weight_decay", "cosine",
    "warmup_steps", "context_frames",
}  # fmt: skip


# ---------------------------------------------------------------------------- pure math
def rope_rotate(x: Tensor, pos: Tensor, base: float = 10000.0) -> Tensor:
    """Rotary position embedding of one position axis.

    Args:
        x: (..., S, d) features, d even; the halves ``(x1, x2)`` are rotated as pairs.
        pos: (S,) positions (any real numbers; 0 leaves a token unrotated).
        base: frequency base: pair i turns by ``pos / base^(2 i / d)``.

    Returns:
        (..., S, d): ``(x1 cos - x2 sin, x1 sin + x2 cos)``; inner products between two
        rotated vectors depend on their positions only through the difference.
    """
    d = x.shape[-1]
    if d == 0:
        return x
    if d % 2:
        raise ValueError(f"rotary features need an even width, got {d}")
    freq = base ** (-torch.arange(0, d, 2, device=x.device, dtype=torch.float32) / d)  # (d/2,)
    ang = pos.to(torch.float32)[:, None] * freq  # (S, d/2)
    cos, sin = ang.cos().to(x.dtype), ang.sin().to(x.dtype)
    x1, x2 = x[..., : d // 2], x[..., d // 2 :]
    return torch.cat([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1)


def rope_3d(x: Tensor, pos: Tensor) -> Tensor:
    """Rotary embedding over (time, row, column): (..., S, d) with positions (S, 3).

    The feature width is split into three equal even chunks (``2 (d // 6)`` each), one per
    axis; the remaining ``d mod 6`` features are left unrotated.
    """
    d = x.shape[-1]
    c = 2 * (d // 6)
    parts = [rope_rotate(x[..., i * c : (i + 1) * c], pos[:, i]) for i in range(3)]
    return torch.cat([*parts, x[..., 3 * c :]], dim=-1)


def rope_tables(pos: Tensor, d: int, base: float = 10000.0) -> tuple[Tensor, Tensor, Tensor]:
    """:func:`rope_3d` as tables computed once per sequence: ``rope_3d(x, pos) == x * cos +
    x[..., perm] * sin`` for every x of width ``d`` (what the blocks apply to q and k).

    Args:
        pos: (S, 3) positions. d: feature width (the attention head's).

    Returns:
        ``(cos (S, d), sin (S, d), perm (d,))``; unrotated features have cos 1 and sin 0, and
        ``sin`` carries the sign of each pair's rotation.
    """
    c = 2 * (d // 6)
    half = c // 2
    cos = torch.ones(pos.shape[0], d, device=pos.device)
    sin = torch.zeros(pos.shape[0], d, device=pos.device)
    perm = torch.arange(d, device=pos.device)
    if half:
        freq = base ** (-torch.arange(0, c, 2, device=pos.device, dtype=torch.float32) / c)
        for i in range(3):
            ang = pos[:, i].to(torch.float32)[:, None] * freq  # (S, c / 2)
            lo, hi = i * c, i * c + half
            cos[:, lo:hi], cos[:, hi : hi + half] = ang.cos(), ang.cos()
            sin[:, lo:hi], sin[:, hi : hi + half] = -ang.sin(), ang.sin()
            perm[lo:hi], perm[hi : hi + half] = perm[hi : hi + half].clone(), perm[lo:hi].clone()
    return cos, sin, perm


def block_causal_mask(
    n_frames: int, tokens_per_frame: int, device: torch.device | str | None = None
) -> Tensor:
    """(S, S) boolean attention mask, S = n_frames * tokens_per_frame: True where token i may
    attend to token j, i.e. where j's frame is not later than i's (within a frame all tokens
    see each other)."""
    frame = torch.arange(n_frames * tokens_per_frame, device=device) // tokens_per_frame
    return frame[None, :] <= frame[:, None]


def token_positions(n_frames: int, grid: tuple[int, int], n_cond: int = 2, device=None) -> Tensor:
    """(S, 3) (time, row, column) of every token of ``n_frames`` frames laid out as
    ``[cond_1..cond_{n_cond}, patches in row-major order]`` per frame; the conditioning
    (action, state) tokens sit at row = column = 0 (their rotation is temporal only)."""
    h, w = grid
    rows = torch.arange(h, device=device).repeat_interleave(w)
    cols = torch.arange(w, device=device).repeat(h)
    frame_sp = torch.cat(
        [torch.zeros(n_cond, 2, dtype=torch.long, device=device), torch.stack([rows, cols], 1)]
    )  # (n_cond + P, 2)
    t = torch.arange(n_frames, device=device).repeat_interleave(n_cond + h * w)
    return torch.cat([t[:, None], frame_sp.repeat(n_frames, 1)], dim=1)


def l1_latent(pred: Tensor, target: Tensor) -> Tensor:
    """Mean absolute difference (the V-JEPA 2-AC latent loss and planning energy), a scalar."""
    return (pred - target).abs().mean()


# ---------------------------------------------------------------------------- the network
class ACBlock(nn.Module):
    """Pre-norm transformer block with rotary 3D positions and an attention mask."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"pred_dim {dim} is not a multiple of pred_heads {heads}")
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(
        self,
        x: Tensor,
        rope: tuple[Tensor, Tensor, Tensor],
        mask: Tensor | None,
        past: tuple[Tensor, Tensor] | None = None,
    ) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """One block over new tokens, optionally after cached earlier ones.

        Args:
            x: (B, S, dim) the new tokens. rope: the :func:`rope_tables` of their positions
                (head width). mask: (S, S_past + S) bool, True where a new token may attend;
                None: everywhere.
            past: the ``(k, v)`` (B or 1, heads, S_past, d_h) of earlier tokens (rotated).

        Returns:
            ``(x (B, S, dim), (k, v))`` with the new tokens' keys and values appended.
        """
        B, S, D = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(B, S, 3, self.heads, -1).permute(2, 0, 3, 1, 4)
        cos, sin, perm = rope
        q = q * cos + q[..., perm] * sin  # = rope_3d(q, pos), (B, heads, S, d_h)
        k = k * cos + k[..., perm] * sin
        if past is not None:
            k = torch.cat([past[0].expand(B, -1, -1, -1), k], dim=2)
            v = torch.cat([past[1].expand(B, -1, -1, -1), v], dim=2)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        x = x + self.proj(y.transpose(1, 2).reshape(B, S, D))
        return x + self.mlp(self.norm2(x)), (k, v)


class ACPredictor(nn.Module):
    """The block-causal action-conditioned predictor over per-frame patch tokens.

    Args:
        latent_dim: encoder token width d. grid: (h, w) patches per frame (P = h w).
        n_action: action size (joint velocities). n_state: state-token input size.
        dim, depth, heads, mlp_ratio: transformer size.
        cond: how actions and states enter, ``"tokens"`` (V-JEPA 2-AC) or ``"add"`` (DINO-WM).
    """

    N_COND = 2  # conditioning tokens per frame with cond="tokens": action, state

    def __init__(
        self,
        latent_dim: int,
        grid: tuple[int, int],
        n_action: int,
        n_state: int,
        dim: int = 128,
        depth: int = 4,
        heads: int = 4,
        mlp_ratio: float = 4.0,
        cond: str = "tokens",
    ) -> None:
        super().__init__()
        if cond not in ("tokens", "add"):
            raise ValueError(f"cond must be 'tokens' or 'add', got {cond!r}")
        # "tokens" (V-JEPA 2-AC): one action and one state token per frame before its patches;
        # "add" (DINO-WM): the action and state embeddings added to every patch token of the
        # frame, the same as DINO-WM's concatenation of them to each patch feature followed
        # by a linear map (a linear map of a concatenation is a sum of linear maps)
        self.cond = cond
        self.n_cond = self.N_COND if cond == "tokens" else 0
        self.grid = (int(grid[0]), int(grid[1]))
        self.P = self.grid[0] * self.grid[1]
        self.embed = nn.Linear(latent_dim, dim)
        self.action_embed = nn.Linear(n_action, dim)
        self.state_embed = nn.Linear(n_state, dim)
        self.blocks = nn.ModuleList(ACBlock(dim, heads, mlp_ratio) for _ in range(depth))
        self.head_dim = dim // heads
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.out = nn.Linear(dim, latent_dim)
        self.apply(self._init)
        for i, b in enumerate(self.blocks):  # residual branches shrink with depth
            b.proj.weight.data.div_(math.sqrt(2.0 * (i + 1)))
            b.mlp[2].weight.data.div_(math.sqrt(2.0 * (i + 1)))

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)

    def forward(self, z: Tensor, actions: Tensor, states: Tensor) -> Tensor:
        """Next-frame predictions for every frame.

        Args:
            z: (B, K, P, d) patch tokens of frames 0..K-1.
            actions: (B, K, n_action) normalised action of each frame (executed after it).
            states: (B, K, n_state) state-token inputs.

        Returns:
            (B, K, P, d): output k predicts the tokens of frame k + 1.
        """
        return self.forward_cached(z, actions, states)[0]

    def forward_cached(
        self,
        z: Tensor,
        actions: Tensor,
        states: Tensor,
        past: list[tuple[Tensor, Tensor]] | None = None,
        first_frame: int = 0,
    ) -> tuple[Tensor, list[tuple[Tensor, Tensor]]]:
        """:meth:`forward` for frames ``first_frame..first_frame+K-1`` after cached earlier
        frames: with block-causal attention the earlier frames' keys and values do not depend
        on later frames, so an autoregressive rollout computes each frame once.

        Args:
            z, actions, states: the new frames, as for :meth:`forward`.
            past: per block, the ``(k, v)`` of frames ``0..first_frame-1`` (batch B or 1),
                as this method returns them; None: no earlier frames.
            first_frame: the time index of the first new frame.

        Returns:
            ``(predictions (B, K, P, d), cache)``, the cache covering every frame so far.
        """
        B, K, P, _ = z.shape
        if P != self.P:
            raise ValueError(f"frames have {P} patch tokens, the predictor expects {self.P}")
        a_emb = self.action_embed(actions)[:, :, None]  # (B, K, 1, dim)
        s_emb = self.state_embed(states)[:, :, None]
        if self.cond == "tokens":
            x = torch.cat([a_emb, s_emb, self.embed(z)], dim=2)  # (B, K, 2 + P, dim)
        else:
            x = self.embed(z) + a_emb + s_emb  # (B, K, P, dim)
        x = x.flatten(1, 2)  # (B, K (n_cond + P), dim): interleaved frame by frame
        T = self.n_cond + P
        mask = None if K == 1 else block_causal_mask(K, T, device=z.device)
        if mask is not None and past is not None:  # every earlier frame is visible
            seen = torch.ones(K * T, past[0][0].shape[2], dtype=torch.bool, device=z.device)
            mask = torch.cat([seen, mask], dim=1)
        pos = token_positions(K, self.grid, self.n_cond, device=z.device)
        pos[:, 0] += first_frame
        rope = tuple(t.to(x.dtype) if t.is_floating_point() else t
                     for t in rope_tables(pos, self.head_dim))  # fmt: skip
        cache = []
        for i, blk in enumerate(self.blocks):
            x, kv = blk(x, rope, mask, None if past is None else past[i])
            cache.append(kv)
        x = x.view(B, K, T, -1)[:, :, self.n_cond :]  # the patch tokens
        return self.out(self.norm(x)), cache


# ---------------------------------------------------------------------------- the model
class VJEPA2AC(PretrainedMixin, pl.LightningModule):
    """Frozen V-JEPA 2 encoder + block-causal action-conditioned predictor (V-JEPA 2-AC style).

    Args (data, linked from the DataModule by ``tactic fit``):
        action_mean, action_std: per-joint action statistics, rad/s (stored as buffers).
        image_size: the dataset's images, px (recorded; frames are resized to the crop).
        context: L, rows of a window before the horizon; the predictor's context is
            ``context_frames`` frames (None: ``ceil(L / frame_stride)``).
        horizon: H, rows after the context.
        n_dof: joints (the action size); None: the length of the action statistics.

    Args (encoder, frozen):
        encoder_path: a V-JEPA 2 folder in Hugging Face format (the released checkpoints,
            docs/pretrained.md). encoder_config: a ``VJEPA2Config`` dict
            (``VJEPA2Encoder.SMALL``: the CPU encoder at its seeded random initialisation);
            filled in automatically so that a checkpoint rebuilds without the folder. A named
            folder is used (and must exist); the configuration otherwise.
        encoder_seed: seed of a random initialisation. crop_fraction: see
            :func:`~tactic.models.vjepa.preprocess_frames`. normalize_latents: layer-norm the
            encoder tokens and the predictions (V-JEPA 2-AC's normalised representations).

    Args (predictor): frame_stride (rows per frame), pred_dim, pred_depth, pred_heads,
        mlp_ratio.

    Args (loss, optimisation): rollout_steps (autoregressive steps of the rollout term),
        rollout_weight (its weight; teacher forcing has weight 1); lr, weight_decay (AdamW),
        warmup_steps (linear warm-up), cosine (cosine decay after it).
    """

    # the frozen encoder class (subclasses swap it: tactic.models.dino_wm uses DINOv2), the
    # predictor's conditioning (ACPredictor's cond) and the hyper-parameters that do not change
    # the module structure
    ENCODER: type = VJEPA2Encoder
    CONDITIONING: str = "tokens"
    NON_ARCH: frozenset = frozenset(_NON_ARCH)
    # a tiny configuration for tests and docs (with VJEPA2Encoder.TINY)
    TINY: dict = dict(frame_stride=1, pred_dim=32, pred_depth=2, pred_heads=2, mlp_ratio=2.0)

    def __init__(
        self,
        # data (linked from the DataModule)
        action_mean: list[float] | None = None,  # per-joint action mean, rad/s
        action_std: list[float] | None = None,  # per-joint action std, rad/s
        image_size: int | tuple[int, int] | None = None,  # px, recorded
        context: int = 8,  # L, rows
        horizon: int = 16,  # H, rows
        n_dof: int | None = None,  # n, joints; None: the length of the action statistics
        # encoder (frozen)
        encoder_path: str | None = None,  # Hugging Face folder of a released V-JEPA 2
        encoder_config: dict | None = None,  # VJEPA2Config dict; filled in automatically
        encoder_seed: int = 0,  # seed of a random encoder initialisation
        crop_fraction: float = PROCESSOR_CROP_FRACTION,  # VJEPA2VideoProcessor: 224 / 256
        normalize_latents: bool = True,  # layer-norm targets and predictions (V-JEPA 2-AC)
        # predictor
        frame_stride: int = 4,  # rows per frame: 40 Hz rows -> 10 Hz frames
        context_frames: int | None = None,  # frames of context; None: ceil(L / frame_stride)
        pred_dim: int = 128,  # V-JEPA 2-AC: 1024
        pred_depth: int = 4,  # V-JEPA 2-AC: 24
        pred_heads: int = 4,  # V-JEPA 2-AC: 16
        mlp_ratio: float = 4.0,
        # loss
        rollout_steps: int = 2,  # autoregressive steps of the rollout loss (V-JEPA 2-AC: 2)
        rollout_weight: float = 1.0,  # weight of the rollout loss (teacher forcing: 1)
        # optimisation
        lr: float = 4.25e-4,
        weight_decay: float = 0.04,
        warmup_steps: int = 0,
        cosine: bool = False,
    ) -> None:
        super().__init__()
        action_mean = None if action_mean is None else [float(v) for v in action_mean]
        action_std = None if action_std is None else [float(v) for v in action_std]
        n_dof = infer_size(n_dof, "n_dof", action_mean, action_std)
        if frame_stride < 1:
            raise ValueError(f"frame_stride must be >= 1, got {frame_stride}")
        # a folder, when named, must exist (its own error says what to download): falling back
        # to encoder_config would train on a random encoder without saying so
        enc_kw = dict(seed=encoder_seed, normalize=normalize_latents, crop_fraction=crop_fraction)
        if encoder_path:
            encoder = self.ENCODER(Path(encoder_path).expanduser(), **enc_kw)
        else:
            encoder = self.ENCODER(config=encoder_config, **enc_kw)
        self.save_hyperparameters()
        self.hparams.update(
            action_mean=action_mean, action_std=action_std, n_dof=n_dof,
            encoder_config=encoder.config_dict(),
            image_size=None if image_size is None else list(_pair(image_size)),
        )  # fmt: skip
        self.encoder = encoder
        m = torch.zeros(n_dof) if action_mean is None else torch.tensor(action_mean)
        s = torch.ones(n_dof) if action_std is None else torch.tensor(action_std)
        if m.shape != (n_dof,) or s.shape != (n_dof,):
            raise ValueError(f"action statistics must have {n_dof} entries")
        self.register_buffer("action_mean", m.float())
        self.register_buffer("action_std", s.float().clamp_min(1e-6))
        self.predictor = ACPredictor(
            encoder.dim, encoder.grid, n_dof, 2 * n_dof, pred_dim, pred_depth, pred_heads,
            mlp_ratio, cond=self.CONDITIONING,
        )  # fmt: skip
        c = self.context_frames
        if c + 1 > self.window_frames:
            raise ValueError(
                f"a window of {context + horizon} rows holds {self.window_frames} frames at "
                f"stride {frame_stride}; the {c} context frames need at least one more: "
                "lengthen the horizon"
            )

    # ------------------------------------------------------------------ sizes
    @property
    def n_dof(self) -> int:
        return int(self.hparams.n_dof)

    @property
    def frame_stride(self) -> int:
        return int(self.hparams.frame_stride)

    @property
    def context_frames(self) -> int:
        """c, encoded frames the predictor starts a rollout from."""
        hp = self.hparams
        if hp.context_frames is not None:
            return max(1, int(hp.context_frames))
        return max(1, math.ceil(hp.context / hp.frame_stride))

    @property
    def window_frames(self) -> int:
        """Frames in a training window of L + H rows."""
        return (self.hparams.context + self.hparams.horizon - 1) // self.frame_stride + 1

    @property
    def tokens_per_frame(self) -> int:
        return self.encoder.tokens_per_frame

    @property
    def latent_dim(self) -> int:
        return self.encoder.dim

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | Path, map_location: Any = "cpu", **overrides: Any) -> VJEPA2AC:
        """Load a ``tactic fit`` checkpoint with weights-only deserialisation, in eval mode.

        The encoder is rebuilt from the stored ``encoder_config`` and filled from the
        checkpoint (the original weights folder is not needed).

        Raises:
            FileNotFoundError, IsADirectoryError, ValueError: the file is missing, a
                directory, empty or unreadable, or holds another model or configuration.
        """
        overrides.setdefault("encoder_path", None)
        return load_checked(cls, path, map_location, set(cls.NON_ARCH), **overrides)

    @classmethod
    def from_config(cls, config: dict) -> VJEPA2AC:
        """For :meth:`from_pretrained`: the encoder is rebuilt from its stored configuration
        (its weights are in the folder), not from the folder it was first loaded from."""
        return cls(**{**config, "encoder_path": None})

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        from tactic.models.world_model import CHECKPOINT_FORMAT

        checkpoint["tactic"] = {"model": type(self).__name__, "format": CHECKPOINT_FORMAT}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        check_checkpoint(checkpoint, type(self).__name__, self.hparams, set(self.NON_ARCH))

    # ------------------------------------------------------------------ planner-side API
    def encode_frames(self, rgb: Tensor) -> Tensor:
        """uint8 RGB frames (..., H, W, 3) -> latents (..., P, d), no gradients."""
        with torch.no_grad():
            return self.encoder.encode(rgb)

    def normalize_actions(self, actions: Tensor) -> Tensor:
        """(..., n) rad/s -> the predictor's normalised action input."""
        return (actions - self.action_mean) / self.action_std

    def predict(self, z: Tensor, actions: Tensor, q: Tensor) -> Tensor:
        """One block-causal pass: frames (B, K, P, d), their actions (B, K, n) rad/s and joint
        states (B, K, n) rad -> next-frame predictions (B, K, P, d)."""
        out = self.predictor(z, self.normalize_actions(actions), joints_to_sincos(q))
        return self._finish(out)

    def _finish(self, out: Tensor) -> Tensor:
        return F.layer_norm(out, (out.shape[-1],)) if self.hparams.normalize_latents else out

    def _cached(self, z, actions, q, past, first_frame):
        out, cache = self.predictor.forward_cached(
            z, self.normalize_actions(actions), joints_to_sincos(q), past, first_frame
        )
        return self._finish(out), cache

    def rollout(
        self,
        z_context: Tensor,
        q_context: Tensor,
        a_context: Tensor | None,
        actions: Tensor,
        q_future: Tensor,
        use_cache: bool = True,
    ) -> Tensor:
        """Autoregressive prediction of N candidate frame-action sequences.

        Args:
            z_context: (N or 1, c, P, d) encoded context frames, oldest first (the three
                context tensors share their batch size).
            q_context: (N or 1, c, n) their joint states, rad.
            a_context: (N or 1, c - 1, n) frame actions executed between them, rad/s (None:
                zero, an arm at rest, e.g. a context of repeated first frames).
            actions: (N, H, n) candidate frame actions a_t..a_{t+H-1}, rad/s.
            q_future: (N, H, n) joint states of the predicted frames t+1..t+H, rad (the
                kinematic integration of the candidates; the last one is not an input).
            use_cache: compute each frame once (keys and values of earlier frames cached, the
                context's shared frames at batch 1); False: re-run the whole sequence at every
                step (the same predictions, the reference the test compares against).

        Returns:
            (N, H, P, d) predicted latents of frames t+1..t+H.
        """
        N, H, n = actions.shape
        c = z_context.shape[1]
        if a_context is None:
            a_context = actions.new_zeros(1, c - 1, n)
        if use_cache:
            past = None
            if c > 1:  # frames before the newest: the same for every candidate
                _, past = self._cached(z_context[:, :-1], a_context, q_context[:, :-1], None, 0)
            z_in, q_in = (
                z_context[:, -1:].expand(N, -1, -1, -1),
                q_context[:, -1:].expand(N, -1, -1),
            )
            preds = []
            for h in range(H):
                nxt, past = self._cached(z_in, actions[:, h : h + 1], q_in, past, c - 1 + h)
                preds.append(nxt)
                z_in, q_in = nxt, q_future[:, h : h + 1]
            return torch.cat(preds, dim=1)
        z = z_context.expand(N, -1, -1, -1)
        q_in = torch.cat([q_context.expand(N, -1, -1), q_future[:, : H - 1]], dim=1)
        a_in = torch.cat([a_context.expand(N, -1, -1), actions], dim=1)  # (N, c - 1 + H, n)
        preds = []
        for h in range(H):
            k = c + h  # frames in the sequence
            nxt = self.predict(z, a_in[:, :k], q_in[:, :k])[:, -1:]  # (N, 1, P, d)
            preds.append(nxt)
            z = torch.cat([z, nxt], dim=1)
        return torch.cat(preds, dim=1)

    # ------------------------------------------------------------------ training
    def frames(self, batch: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """A (B, T) window of rows -> frames: latents (B, F, P, d), joint states (B, F, n) rad
        and frame actions (B, F - 1, n) rad/s (the mean command over each frame's rows)."""
        s = self.frame_stride
        T = batch.batch_size[1]
        F_ = (T - 1) // s + 1
        if F_ < 2:
            raise ValueError(f"a window of {T} rows at stride {s} holds fewer than 2 frames")
        if keys.RGB not in batch.keys(True):
            raise KeyError(
                "the V-JEPA predictor trains on RGB frames: the batch has none (a dataset "
                "collected without images, or EpisodeDataModule(images=False))"
            )
        rows = torch.arange(F_, device=batch.device) * s
        rgb = batch.get(keys.RGB)[:, rows]  # (B, F, H, W, 3)
        q = batch.get(keys.Q)[:, rows].float()
        a = batch.get(keys.ACTION)[:, : (F_ - 1) * s].float()
        a = a.reshape(a.shape[0], F_ - 1, s, -1).mean(2)
        return self.encode_frames(rgb), q, a

    def losses(self, batch: TensorDictBase, horizon: int | None = None) -> dict[str, Tensor]:
        """Teacher-forcing and rollout L1 on a (B, T) batch of rows (see :meth:`frames` and
        :meth:`latent_losses`)."""
        return self.latent_losses(*self.frames(batch), horizon=horizon)

    def latent_losses(
        self, z: Tensor, q: Tensor, a: Tensor, horizon: int | None = None
    ) -> dict[str, Tensor]:
        """Teacher-forcing and rollout L1 on frames: latents (B, F, P, d), joint states
        (B, F, n), frame actions (B, F - 1, n); with ``horizon`` the rollout runs that many
        frames (validation: the whole window, per step and against copy-last)."""
        F_ = z.shape[1]
        teacher = l1_latent(self.predict(z[:, :-1], a, q[:, :-1]), z[:, 1:])
        c = min(self.context_frames, F_ - 1)
        R = min(horizon or self.hparams.rollout_steps, F_ - c)
        zr = self.open_loop(z[:, :c], q, a, R)
        err = (zr - z[:, c : c + R]).abs().mean((0, 2, 3))  # (R,)
        rollout = err.mean()
        out = {
            "loss": teacher + self.hparams.rollout_weight * rollout,
            "teacher": teacher,
            "rollout": rollout,
        }
        if horizon is not None:
            copy = (z[:, c - 1 : c] - z[:, c : c + R]).abs().mean((0, 2, 3))  # z_t persists
            for k in range(R):
                out[f"rollout_h{k + 1}"] = err[k]
                out[f"copy_h{k + 1}"] = copy[k]
            out["copy"] = copy.mean()
            out["rollout_rel"] = rollout / copy.mean().clamp_min(1e-12)
        return out

    def open_loop(self, z_context: Tensor, q: Tensor, a: Tensor, steps: int) -> Tensor:
        """The rollout of training: from c context latents (B, c, P, d), the window's joint
        states q (B, >= c + steps - 1, n) and frame actions a (B, >= c + steps - 1, n), feed
        ``steps`` predictions back (no cache; gradients flow) -> (B, steps, P, d)."""
        c = z_context.shape[1]
        zr = z_context
        for r in range(steps):
            nxt = self.predict(zr, a[:, : c + r], q[:, : c + r])[:, -1:]
            zr = torch.cat([zr, nxt], dim=1)
        return zr[:, c:]

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        terms = self.losses(batch)
        B = batch.batch_size[0]
        self.log_dict({f"train/{k}": v for k, v in terms.items()}, batch_size=B)
        self.log("train_loss", terms["loss"], prog_bar=True, batch_size=B, logger=False)
        return terms["loss"]

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        terms = self.losses(batch, horizon=self.window_frames)
        self.log_dict({f"val/{k}": v for k, v in terms.items()}, batch_size=batch.batch_size[0])

    def configure_optimizers(self):
        hp = self.hparams
        params = [p for p in self.parameters() if p.requires_grad]  # the predictor
        opt = torch.optim.AdamW(params, lr=hp.lr, weight_decay=hp.weight_decay)
        if not (hp.cosine or hp.warmup_steps):
            return opt
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warm = min(int(hp.warmup_steps), total)

        def factor(step: int) -> float:
            if step < warm:
                return (step + 1) / warm
            if not hp.cosine:
                return 1.0
            t = (step - warm) / max(1, total - warm)
            return 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def _pair(x: int | Sequence[int]) -> tuple[int, int]:
    if isinstance(x, int):
        return (x, x)
    h, w = (int(v) for v in x)
    return (h, w)
