"""Training objective and validation metrics of the latent dynamics, as pure tensor functions.

Convention: squared latent errors are averaged over the d_z dimensions and summed over
horizon steps, i.e. the paper's ``sum_k ||z_hat_{t+k} - sg[z_{t+k}]||^2`` divided by d_z (the
ratio between the teacher-forced and the multistep terms is the paper's).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from tactic.models.predictor import StepFn


def context_windows(x: Tensor, L: int) -> Tensor:
    """All length-L windows along dim 1: (B, T, ...) -> (B, T - L + 1, L, ...)."""
    w = x.unfold(1, L, 1)  # (B, T-L+1, ..., L)
    return w.movedim(-1, 2)


def latent_sq_error(pred: Tensor, target: Tensor, weight: Tensor | None = None) -> Tensor:
    """Squared error averaged over the latent dimension: (..., d) -> (...).

    ``weight`` (d,): per-dimension weights with mean 1 (e.g. :func:`modality_weights`), so the
    weighted error keeps the scale of the plain one.
    """
    sq = (pred - target).pow(2)
    return (sq * weight).mean(-1) if weight is not None else sq.mean(-1)


def modality_weights(segments: dict[str, slice], d: int) -> Tensor:
    """(d,) per-dimension loss weights that give every modality's block the same total weight.

    A plain mean over dimensions weighs a modality by its width (the image projections are
    3/4 of the paper's 384 dimensions, proprioception 1/8); with these weights each of the M
    blocks contributes 1/M of the loss. The weights average to 1.

    Examples:
        >>> w = modality_weights({"img": slice(0, 6), "prop": slice(6, 8)}, 8)
        >>> [round(x, 3) for x in w.tolist()], float(w.mean())
        ([0.667, 0.667, 0.667, 0.667, 0.667, 0.667, 2.0, 2.0], 1.0)
    """
    w = torch.zeros(d)
    for s in segments.values():
        n = len(range(d)[s])
        w[s] = d / (len(segments) * n)
    return w


def teacher_forced(step: StepFn, z: Tensor, c: Tensor, L: int) -> Tensor:
    """One-step predictions from ground-truth windows over a segment.

    ``z`` (B, T, d) encoded latents, ``c`` (B, T, d_a) action embeddings (c_t for the action
    executed after observation t). Returns (B, H, d) with H = T - L: entry k - 1 predicts
    z_{L-1+k} from the true window z_{k-1..L-2+k} (the teacher-forced prediction of z_{t+k}).
    """
    B, T, d = z.shape
    H = T - L
    zw = context_windows(z, L)[:, :H]  # (B, H, L, d)
    cw = context_windows(c, L)[:, :H]
    return step(zw.flatten(0, 1), cw.flatten(0, 1)).view(B, H, d)


def latent_losses(
    step: StepFn,
    z: Tensor,
    c: Tensor,
    L: int,
    k_roll: int = 2,  # K_roll
    lam: float = 0.25,  # lambda_k
    weight: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """L_teacher and L_multistep of the paper over a batch of segments.

    Args:
        step: one-step predictor (window (N, L, d), (N, L, d_a)) -> (N, d).
        z: (B, T, d) latents of the segment (targets are detached here: sg[z]).
        c: (B, T, d_a) action embeddings.
        L: context length; the segment holds H = T - L prediction steps.
        k_roll, lam: multistep horizon and weight; the k-step autoregressive predictions
            z_hat^<k>_{t+k} (k = 2..K_roll) are formed from every start that fits in the segment
            and averaged over starts (the paper has one start per segment).
        weight: (d,) per-dimension weights of the squared error (None: a plain mean).

    Returns:
        ``(teacher, multistep, z_hat)``: scalar losses (batch means) and the teacher-forced
        predictions (B, H, d).
    """
    B, T, _ = z.shape
    H = T - L
    target = z.detach()
    z_hat = teacher_forced(step, z, c, L)
    teacher = latent_sq_error(z_hat, target[:, L:], weight).sum(-1).mean()
    multistep = z.new_zeros(())
    win = context_windows(z, L)[:, :H]  # (B, H, L, d): true windows ending at t = L-1 .. T-2
    cw_all = context_windows(c, L)  # (B, T-L+1, L, d_a): action windows starting at s
    prev = z_hat
    for k in range(2, k_roll + 1):
        S = H - k + 1  # starts s with t + k <= T - 1
        if S < 1:
            break
        win = torch.cat([win[:, :S, 1:], prev[:, :S, None]], dim=2)  # ends at z_hat_{t+k-1}
        cw = cw_all[:, k - 1 : k - 1 + S]
        prev = step(win.flatten(0, 1), cw.flatten(0, 1)).view(B, S, -1)
        err = latent_sq_error(prev, target[:, L + k - 1 : L + k - 1 + S], weight)
        multistep = multistep + lam * err.mean()
    return teacher, multistep, z_hat


def variance_hinge(z: Tensor, target_std: float = 1.0, eps: float = 1e-4) -> tuple[Tensor, Tensor]:
    """Collapse guard (VICReg's variance term): mean_d relu(target_std - std_d(z)).

    ``z`` (..., d), statistics over all leading dims. Returns ``(loss, per-dim variance (d,))``.
    """
    flat = z.reshape(-1, z.shape[-1])
    var = flat.var(0) if len(flat) > 1 else torch.zeros_like(flat[0])
    return torch.relu(target_std - torch.sqrt(var + eps)).mean(), var.detach()


# ---------------------------------------------------------------- contact metrics (histograms)


def contact_histogram(probs: Tensor, labels: Tensor, bins: int = 100) -> Tensor:
    """Counts of predicted probabilities by label: (2, bins), row 0 negatives, row 1 positives.

    ``probs`` and ``labels`` of the same shape; bin i covers [i / bins, (i + 1) / bins).
    Histograms add over batches, so F1 and AUROC over a whole validation set need no stored
    predictions.
    """
    idx = (probs.detach().clamp(0, 1) * bins).long().clamp_max(bins - 1).flatten()
    lab = labels.flatten().long().clamp(0, 1)
    h = torch.zeros(2 * bins, dtype=torch.float64, device=probs.device)
    h.index_add_(0, lab * bins + idx, torch.ones_like(idx, dtype=torch.float64))
    return h.view(2, bins)


def f1_from_histogram(hist: Tensor, threshold: float = 0.5) -> float:
    """Binary F1 at ``threshold`` (a bin edge) from a (2, bins) histogram; NaN if undefined."""
    bins = hist.shape[1]
    cut = int(round(threshold * bins))
    tp = float(hist[1, cut:].sum())
    fn = float(hist[1, :cut].sum())
    fp = float(hist[0, cut:].sum())
    denom = 2 * tp + fp + fn
    return 2 * tp / denom if denom > 0 else math.nan


def auroc_from_histogram(hist: Tensor) -> float:
    """Area under the ROC curve from a (2, bins) histogram (ties within a bin count half).

    NaN when one class is absent.
    """
    neg, pos = hist[0].double(), hist[1].double()
    n_neg, n_pos = float(neg.sum()), float(pos.sum())
    if n_neg == 0 or n_pos == 0:
        return math.nan
    # P(score_pos > score_neg) + 0.5 P(tie), bin by bin: negatives strictly below each bin
    neg_below = torch.cumsum(neg, 0) - neg
    return float((pos * (neg_below + 0.5 * neg)).sum() / (n_pos * n_neg))
