"""C3: the latent dynamics F_l (AdaLN ViT predictor), the draft predictor and their rollout.

Token layout: a window of L latents ``z_{t-L+1..t}``, token j conditioned (AdaLN) on the action
executed after observation j, ``phi_act(a_j)``; with a frame-causal mask, the output at the last
token is ``z_hat_{t+1}``. Rollouts slide the window: append the prediction, drop the oldest.

Examples:
    >>> import torch
    >>> enc = ActionEncoder(action_dim=4, n_dof=7)
    >>> f = LatentPredictor(latent_dim=16, action_dim=4, context=3, dim=32, depth=2, heads=4)
    >>> z_ctx, u = torch.randn(5, 3, 16), torch.randn(5, 2 + 8, 7)   # (N, L, d), (N, L-1+H, 7)
    >>> sliding_window_rollout(f.step, z_ctx, enc(u)).shape           # (N, H, d)
    torch.Size([5, 8, 16])
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

StepFn = Callable[[Tensor, Tensor], Tensor]  # (z (N, L, d), c (N, L, d_a)) -> z_next (N, d)


def frame_causal_mask(n: int, device: torch.device | str | None = None) -> Tensor:
    """Boolean (n, n) attention mask, True where frame i may attend to frame j (j <= i)."""
    return torch.ones(n, n, dtype=torch.bool, device=device).tril()


class ActionEncoder(nn.Module):
    """phi_act: per-dimension normalisation with dataset statistics, then Conv1d(kernel 1).

    Args:
        action_dim: d_a, embedding width.
        n_dof: action size n (joint velocities, rad/s); None: the length of ``mean`` or ``std``.
        mean, std: per-dimension action statistics; buffers, so they travel in checkpoints.
    """

    def __init__(
        self,
        action_dim: int = 10,  # d_a
        n_dof: int | None = None,  # n
        mean: Sequence[float] | None = None,
        std: Sequence[float] | None = None,
    ) -> None:
        super().__init__()
        n_dof = infer_size(n_dof, "n_dof", mean, std)
        m = torch.zeros(n_dof) if mean is None else torch.as_tensor(mean, dtype=torch.float32)
        s = torch.ones(n_dof) if std is None else torch.as_tensor(std, dtype=torch.float32)
        if m.shape != (n_dof,) or s.shape != (n_dof,):
            raise ValueError(
                f"action statistics must have {n_dof} entries, got {m.shape}, {s.shape}"
            )
        self.register_buffer("mean", m)
        self.register_buffer("std", s.clamp_min(1e-6))
        self.conv = nn.Conv1d(n_dof, action_dim, kernel_size=1, stride=1)

    def forward(self, actions: Tensor) -> Tensor:
        """Actions (..., T, n_dof) rad/s -> embeddings (..., T, d_a)."""
        x = (actions - self.mean) / self.std
        lead = x.shape[:-2]
        x = x.reshape(-1, *x.shape[-2:]).transpose(1, 2)  # (B, n_dof, T)
        return self.conv(x).transpose(1, 2).reshape(*lead, x.shape[-1], -1)


def infer_size(size: int | None, name: str, *stats: Sequence[float] | None) -> int:
    """``size``, or else the length of the first of ``stats`` that is given.

    Sizes come from the robot or the data (linked by ``tactic fit``), never from a constant;
    per-dimension statistics carry the size with them.

    Raises:
        ValueError: when neither a size nor statistics are given.
    """
    if size is not None:
        return int(size)
    for s in stats:
        if s is not None:
            return len(s)
    raise ValueError(
        f"{name} is not known: pass it (the robot's size; `tactic fit` links it from the "
        "DataModule) or per-dimension statistics"
    )


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale) + shift


class AdaLNBlock(nn.Module):
    """Pre-norm transformer block whose LayerNorms are modulated by the action embedding.

    Per block and token, ``Linear(SiLU(c))`` gives (shift, scale, gate) for the attention and the
    MLP branches (DiT's adaLN; with ``zero_init`` the modulation starts at zero, so every block
    starts as the identity).
    """

    def __init__(
        self, dim: int, heads: int, cond_dim: int, mlp_ratio: float = 4.0, zero_init: bool = True
    ) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"hidden size {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(approximate="tanh"),
                                 nn.Linear(hidden, dim))  # fmt: skip
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(cond_dim, 6 * dim))
        if zero_init:
            nn.init.zeros_(self.ada[1].weight)
            nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: Tensor, c: Tensor, mask: Tensor) -> Tensor:
        """``x`` (N, L, D) tokens, ``c`` (N, L, d_a) per-token condition, ``mask`` (L, L) bool."""
        sh1, sc1, g1, sh2, sc2, g2 = self.ada(c).chunk(6, dim=-1)
        n, l, d = x.shape
        q, k, v = (
            self.qkv(modulate(self.norm1(x), sh1, sc1)).view(n, l, 3, self.heads, -1).unbind(2)
        )
        a = F.scaled_dot_product_attention(
            q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2), attn_mask=mask
        )  # (N, heads, L, D / heads)
        x = x + g1 * self.proj(a.transpose(1, 2).reshape(n, l, d))
        return x + g2 * self.mlp(modulate(self.norm2(x), sh2, sc2))

    def forward_last(self, x: Tensor, c: Tensor) -> Tensor:
        """:meth:`forward` for the last token only, (N, l, D) -> (N, 1, D).

        Keys and values still come from every token, but the query, the projection and the
        MLP run on the last token alone (under the frame-causal mask the last token attends
        to all, so no mask is needed). Same math as ``forward(x, c, mask)[:, -1:]``.
        """
        sh1, sc1, g1, sh2, sc2, g2 = self.ada(c).chunk(6, dim=-1)
        n, l, d = x.shape
        h = modulate(self.norm1(x), sh1, sc1)
        w, b = self.qkv.weight, self.qkv.bias
        q = F.linear(h[:, -1:], w[:d], b[:d]).view(n, 1, self.heads, -1)
        k, v = F.linear(h, w[d:], b[d:]).view(n, l, 2, self.heads, -1).unbind(2)
        a = F.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2))
        x = x[:, -1:] + g1[:, -1:] * self.proj(a.transpose(1, 2).reshape(n, 1, d))
        return x + g2[:, -1:] * self.mlp(modulate(self.norm2(x), sh2[:, -1:], sc2[:, -1:]))


class LatentPredictor(nn.Module):
    """F_l: ViT predictor over a window of latents with frame-causal attention and AdaLN actions.

    Args:
        latent_dim: d_z.
        action_dim: d_a, width of the action embedding that conditions every block.
        context: L, the largest window (size of the registered causal-mask buffer).
        dim, depth, heads: hidden size, blocks, attention heads.
        predict_delta: predict ``z_hat_{t+1} - z_t`` (zero-initialised head: starts as a copy of
            the last latent) instead of ``z_hat_{t+1}``.
        action_input: also add a projection of each token's action embedding to the token
            itself (besides the AdaLN modulation of every block). AdaLN alone starts at zero
            and, on small data, the trained predictor hardly responds to the actions (issue 14's
            gates); the additive path gives the actions a direct gradient from the first step.
    """

    def __init__(
        self,
        latent_dim: int = 384,  # d_z
        action_dim: int = 10,  # d_a
        context: int = 3,  # L
        dim: int = 384,  # predictor hidden size
        depth: int = 6,  # predictor blocks
        heads: int = 8,  # attention heads
        mlp_ratio: float = 4.0,
        predict_delta: bool = True,
        action_input: bool = False,
    ) -> None:
        super().__init__()
        self.context, self.predict_delta = context, predict_delta
        self.inp = nn.Linear(latent_dim, dim)
        self.act_in = nn.Linear(action_dim, dim) if action_input else None
        self.pos = nn.Parameter(torch.randn(1, context, dim) * 0.02)
        self.blocks = nn.ModuleList(
            [AdaLNBlock(dim, heads, action_dim, mlp_ratio) for _ in range(depth)]
        )
        self.norm = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.final_ada = nn.Sequential(nn.SiLU(), nn.Linear(action_dim, 2 * dim))
        self.out = nn.Linear(dim, latent_dim)
        for lin in (self.final_ada[1], self.out):
            nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)
        # device-agnostic: the buffer moves with .to(); not persistent (rebuilt from `context`)
        self.register_buffer("causal_mask", frame_causal_mask(context), persistent=False)

    def forward(self, z: Tensor, c: Tensor) -> Tensor:
        """Per-token next-latent predictions: ``z`` (N, l, d_z), ``c`` (N, l, d_a), l <= L.

        Output (N, l, d_z); token j predicts z_{j+1} from tokens <= j.
        """
        l = self._check_window(z.shape[1])
        x = self._tokens(self.inp(z), c, l)
        mask = self.causal_mask[:l, :l]
        for blk in self.blocks:
            x = blk(x, c, mask)
        sh, sc = self.final_ada(c).chunk(2, dim=-1)
        out = self.out(modulate(self.norm(x), sh, sc))
        return z + out if self.predict_delta else out

    def _tokens(self, proj: Tensor, c: Tensor, l: int) -> Tensor:
        """Window tokens (N, l, D) from projected latents ``proj`` and action embeddings ``c``."""
        x = proj + self.pos[:, :l]
        return x if self.act_in is None else x + self.act_in(c)

    def _check_window(self, l: int) -> int:
        if l > self.context:
            raise ValueError(
                f"window of {l} latents exceeds the predictor context L={self.context}"
            )
        return l

    def step(self, z: Tensor, c: Tensor) -> Tensor:
        """One step of F_l: window (N, l, d_z), (N, l, d_a) -> z_hat_{t+1} (N, d_z).

        Equals ``self(z, c)[:, -1]``; computes only what the last token's output needs.
        """
        l = self._check_window(z.shape[1])
        return self._step_tokens(self._tokens(self.inp(z), c, l), z[:, -1], c)

    def _step_tokens(self, x: Tensor, z_last: Tensor, c: Tensor) -> Tensor:
        """Blocks on embedded window tokens x (N, l, D); the last token's prediction (N, d_z)."""
        mask = self.causal_mask[: x.shape[1], : x.shape[1]]
        for blk in self.blocks[:-1]:
            x = blk(x, c, mask)
        x = self.blocks[-1].forward_last(x, c)  # (N, 1, D)
        sh, sc = self.final_ada(c[:, -1:]).chunk(2, dim=-1)
        out = self.out(modulate(self.norm(x), sh, sc))[:, 0]
        return z_last + out if self.predict_delta else out

    def rollout(self, z_context: Tensor, c: Tensor) -> Tensor:
        """:func:`sliding_window_rollout` of :meth:`step`, reusing the input projections.

        A latent's input projection does not depend on its place in the window (the
        position embedding is added afterwards), so each step projects only the newest
        prediction. Same arguments and result as ``sliding_window_rollout(self.step, ...)``.
        """
        L = z_context.shape[1]
        H = c.shape[1] - L + 1
        if H < 1:
            raise ValueError(f"need at least L={L} action embeddings, got {c.shape[1]}")
        self._check_window(L)
        proj, z_last, out = self.inp(z_context), z_context[:, -1], []
        for i in range(H):
            ci = c[:, i : i + L]
            z_last = self._step_tokens(self._tokens(proj, ci, L), z_last, ci)
            out.append(z_last)
            proj = torch.cat([proj[:, 1:], self.inp(z_last)[:, None]], dim=1)
        return torch.stack(out, dim=1)


class DraftPredictor(nn.Module):
    """F_l^draft: a two-layer MLP on the flattened window of latents and action embeddings.

    Same interface as :meth:`LatentPredictor.step`; predicts the change of the last latent.
    """

    def __init__(
        self, latent_dim: int = 384, action_dim: int = 10, context: int = 3, hidden: int = 512
    ) -> None:
        super().__init__()
        self.context = context
        self.net = nn.Sequential(
            nn.Linear(context * (latent_dim + action_dim), hidden), nn.GELU(),
            nn.Linear(hidden, latent_dim),
        )  # fmt: skip
        nn.init.zeros_(self.net[2].weight)
        nn.init.zeros_(self.net[2].bias)

    def step(self, z: Tensor, c: Tensor) -> Tensor:
        """Window (N, L, d_z), (N, L, d_a) -> z_hat_{t+1} (N, d_z). Needs a full window."""
        if z.shape[1] != self.context:
            raise ValueError(f"the draft predictor needs a window of L={self.context} latents")
        return z[:, -1] + self.net(torch.cat([z, c], dim=-1).flatten(1))

    def rollout(self, z_context: Tensor, c: Tensor) -> Tensor:
        """:func:`sliding_window_rollout` of :meth:`step` (same contract as the full one's)."""
        return sliding_window_rollout(self.step, z_context, c)


def sliding_window_rollout(step: StepFn, z_context: Tensor, c: Tensor) -> Tensor:
    """Autoregressive rollout: append each prediction to the window and drop the oldest.

    Args:
        step: one-step predictor, window (N, L, d), (N, L, d_a) -> (N, d).
        z_context: (N, L, d) latents z_{t-L+1..t}.
        c: (N, L-1+H, d_a) action embeddings for a_{t-L+1..t+H-1} (the first L-1 are the actions
            already executed between the context frames).

    Returns:
        (N, H, d) predicted latents z_hat_{t+1..t+H}.
    """
    L = z_context.shape[1]
    H = c.shape[1] - L + 1
    if H < 1:
        raise ValueError(f"need at least L={L} action embeddings, got {c.shape[1]}")
    win, out = z_context, []
    for i in range(H):
        nxt = step(win, c[:, i : i + L])
        out.append(nxt)
        win = torch.cat([win[:, 1:], nxt[:, None]], dim=1)
    return torch.stack(out, dim=1)
