"""Calibrate the latent goal cost in metres: how much latent distance is one metre of the arm?

The planner's latent goal cost is ``c = mean_d (z_hat - z_g)^2``. Its scale is learned (the
variance hinge, the encoder's widths), so a fixed weight ``w_goal`` means something different
for every model; on the shipped models it let the noisiest term decide the ranking (issue 14).
This module fits, on held-out episodes, the factor ``alpha`` (latent units per m^2) of

    mean_d (z_t - z_s)^2  ~=  alpha * ||p_t - p_s||^2,

over pairs of frames (t, s) of the same episode (hindsight goals: frame s plays the goal),
p the end-effector position. ``c / alpha`` is then the squared end-effector distance the
latent *claims*, in m^2: the unit of the kinematic position term, so
``w_goal * c / (alpha sigma_p^2)`` with ``w_goal = lambda_ee`` weighs the latent term like the
kinematic one would weigh the same distance (:class:`~tactic.planners.hybrid.HybridRollout`
does this when the world model carries ``goal_scale``). The fit also reports how well the
latent distance tracks the end-effector distance (R^2 through the origin, Spearman's rho).

Command::

    tactic bench goal-scale --world-model CKPT --data ROOT [--write]

Examples:
    >>> import torch
    >>> d2 = torch.tensor([0.01, 0.04, 0.09])
    >>> fit_goal_scale(3.0 * d2, d2)["alpha"]
    3.0
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from tactic import keys


def fit_goal_scale(latent_sq: Tensor, ee_sq: Tensor) -> dict:
    """Least squares through the origin of ``latent_sq ~ alpha * ee_sq``.

    Args:
        latent_sq: (P,) ``mean_d (z_t - z_s)^2`` of P frame pairs.
        ee_sq: (P,) ``||p_t - p_s||^2`` of the same pairs, m^2.

    Returns:
        ``alpha`` (latent units per m^2), ``r2`` (of the fit through the origin, against the
        mean), ``spearman`` (rank correlation of the two distances) and ``pairs``.
    """
    x, y = ee_sq.double().flatten(), latent_sq.double().flatten()
    if x.numel() < 2 or float(x.square().sum()) == 0:
        raise ValueError("need at least two frame pairs with distinct end-effector positions")
    alpha = float((x * y).sum() / x.square().sum())
    resid = y - alpha * x
    r2 = 1.0 - float(resid.square().sum() / (y - y.mean()).square().sum().clamp_min(1e-30))
    from tactic.bench.gates import spearman

    rho = spearman(x.numpy(), y.numpy())
    return {"alpha": alpha, "r2": r2, "spearman": float(rho), "pairs": int(x.numel())}


@torch.no_grad()
def episode_pairs(
    model, episodes, pairs_per_episode: int = 200, batch: int = 256, seed: int = 0
) -> tuple[Tensor, Tensor]:
    """Latent and end-effector squared distances of random frame pairs within episodes.

    Args:
        model: a :class:`~tactic.models.WorldModel` (its ``encode``).
        episodes: (rows,) episode TensorDicts of a dataset (``EpisodeStore`` items).
        pairs_per_episode: pairs drawn per episode (uniform, t != s).
        batch: frames encoded per forward pass.

    Returns:
        ``(latent_sq (P,), ee_sq (P,))``.
    """
    rng = np.random.default_rng(seed)
    lat, ee = [], []
    for td in episodes:
        n = td.batch_size[0]
        if n < 2:
            continue
        z = torch.cat([model.encode(td[i : i + batch]) for i in range(0, n, batch)])  # (n, d)
        p = td.get(keys.EE_POS).to(z)  # (n, 3)
        t = rng.integers(0, n, pairs_per_episode)
        s = (t + rng.integers(1, n, pairs_per_episode)) % n  # s != t
        lat.append((z[t] - z[s]).square().mean(-1))
        ee.append((p[t] - p[s]).square().sum(-1))
    if not lat:
        raise ValueError("no episode with two or more frames")
    return torch.cat(lat), torch.cat(ee)


def calibrate(model, root, split: str = "val", pairs_per_episode: int = 200, seed: int = 0) -> dict:
    """Fit ``goal_scale`` of ``model`` on the held-out (``split="val"``) or all episodes of the
    dataset at ``root``, split as ``tactic fit`` splits it (same seed and fraction)."""
    from tactic.data.datamodule import EpisodeDataModule

    dm = EpisodeDataModule(root=root, context=model.context, horizon=1, seed=0)
    which = {"val": dm.val_episodes, "train": dm.train_episodes}.get(split)
    idx = range(len(dm.store)) if split == "all" else which
    if idx is None:
        raise ValueError(f"split must be 'val', 'train' or 'all', not {split!r}")
    eps = [dm.store[i] for i in idx]
    lat, ee = episode_pairs(model, eps, pairs_per_episode, seed=seed)
    out = fit_goal_scale(lat, ee)
    out.update(split=split, episodes=len(eps))
    return out
