"""Diffusion Policy (Chi et al., RSS 2023) as a LightningModule: encoder, noise predictor, EMA.

``a_{t-T_o+1 .. t-T_o+T_p} ~ p(A | O_t, g)``: an action chunk of T_p joint-velocity commands is
drawn by denoising Gaussian noise with the conditional 1-D U-Net of
:mod:`~tactic.baselines.diffusion_policy.unet`, conditioned on the features of the last T_o
observations and the goal (FiLM). Training is behaviour cloning with the DDPM objective
(``diffusers.DDPMScheduler``: 100 steps, squared-cosine betas, epsilon prediction): for a
random step k, ``x_k = sqrt(abar_k) x_0 + sqrt(1 - abar_k) eps`` and the loss is
``||eps - eps_theta(x_k, k, c)||^2``. Inference uses ``diffusers.DDIMScheduler`` (eta = 0,
deterministic given the initial noise) with fewer steps. An exponential moving average of
the weights (the original's schedule, decay ``1 - (1 + step)^-0.75`` capped at 0.9999) is
kept and used for sampling.

Observation features per step (concatenated over the T_o steps, then the goal once):

- proprioception: q, qd, ee_pos standardised with the dataset's mean / std, ee_quat as is;
- taxels: the CoordConv taxel net of :class:`tactic.models.encoders.TaxelEncoder`;
- images: a small CNN with GroupNorm and a spatial soft-argmax over the 5-channel stack
  RGB / depth / proximity mask (the original uses a GroupNorm ResNet-18 with spatial softmax);
- goal (row t): goal position standardised like ee_pos, goal quaternion, and the goal offset
  ``(p_goal - p_ee) / goal_scale``.

Action and observation statistics are buffers of the module (they travel inside the
checkpoint); actions are scaled to [-1, 1] by the dataset's per-joint min / max, as the
original's "limits" normaliser does.

Examples:
    >>> import torch
    >>> from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy
    >>> p = DiffusionPolicy(n_taxels=4, n_dof=2, use_images=False, pred_horizon=8,
    ...                     action_horizon=4, down_dims=(8, 16), step_dim=8, tactile_dim=4)
    >>> p.sample(p.example_batch(3), seed=0).shape
    torch.Size([3, 8, 2])
"""

from __future__ import annotations

import copy
import inspect
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.baselines.diffusion_policy.data import GOAL_KEYS, IMAGE_KEYS, LOW_DIM_KEYS
from tactic.baselines.diffusion_policy.unet import ConditionalUnet1D
from tactic.models.encoders import TaxelEncoder
from tactic.models.world_model import read_checkpoint

log = logging.getLogger(__name__)

# statistics the policy normalises with: name in the dataset stats -> width (n: joints)
_STAT_NAMES = ("action", "q", "qd", "ee_pos")


def spatial_soft_argmax(x: Tensor) -> Tensor:
    """Expected image coordinates of each channel's softmax: (N, C, H, W) -> (N, 2 C) in
    [-1, 1] (x then y per channel), the keypoints of Levine et al. / robomimic."""
    n, c, h, w = x.shape
    p = x.flatten(2).softmax(-1).view(n, c, h, w)
    ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
    xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
    ex = (p.sum(2) * xs).sum(-1)  # (N, C)
    ey = (p.sum(3) * ys).sum(-1)
    return torch.stack([ex, ey], dim=-1).flatten(1)


class ImageEncoder(nn.Module):
    """RGB-D + proximity mask (N, 5, H, W) -> (N, out_dim): strided convs with GroupNorm /
    Mish, spatial soft-argmax keypoints, a linear layer."""

    def __init__(self, channels: Sequence[int] = (16, 32, 32), out_dim: int = 64) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 5
        for i, co in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c, co, k, stride=2, padding=k // 2),
                       nn.GroupNorm(max(1, co // 8), co), nn.Mish()]  # fmt: skip
            c = co
        self.net = nn.Sequential(*layers)
        self.out = nn.Linear(2 * c, out_dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.out(spatial_soft_argmax(self.net(x)))


def image_stack(rgb: Tensor, depth: Tensor, mask: Tensor, depth_max: float) -> Tensor:
    """(N, H, W, 3) uint8, (N, H, W) m, (N, H, W) [0, 1] -> (N, 5, H, W) in [0, 1] (depth
    divided by ``depth_max`` and clipped)."""
    x = rgb.permute(0, 3, 1, 2).to(torch.float32) / 255.0
    d = (depth / depth_max).clamp(0.0, 1.0)[:, None]
    return torch.cat([x, d, mask.clamp(0.0, 1.0)[:, None]], dim=1)


class ObservationFeatures(nn.Module):
    """Observation history and goal -> the global conditioning vector (B, cond_dim).

    Args:
        n_dof: n joints; n_taxels: N_s taxels.
        obs_horizon: T_o.
        use_images, use_tactile: which modalities are read.
        image_channels, image_dim: CNN widths and image feature size.
        tactile_dim, taxel_channels: taxel embedding size and CoordConv width.
        depth_max: m, depth scale; goal_scale: m, scale of the goal offset.
    """

    def __init__(
        self,
        n_dof: int,
        n_taxels: int,
        obs_horizon: int,
        use_images: bool = True,
        use_tactile: bool = True,
        image_channels: Sequence[int] = (16, 32, 32),
        image_dim: int = 64,
        tactile_dim: int = 32,
        taxel_channels: int = 8,
        depth_max: float = 2.0,
        goal_scale: float = 0.1,
    ) -> None:
        super().__init__()
        self.obs_horizon, self.depth_max, self.goal_scale = obs_horizon, depth_max, goal_scale
        self.image = ImageEncoder(image_channels, image_dim) if use_images else None
        self.taxels = (
            TaxelEncoder(tactile_dim, n_taxels, taxel_channels, depth=2) if use_tactile else None
        )
        per_step = 2 * n_dof + 3 + 4  # q, qd, ee_pos, ee_quat
        per_step += image_dim * use_images + tactile_dim * use_tactile
        self.cond_dim = obs_horizon * per_step + 3 + 4 + 3

    def forward(self, batch: TensorDictBase, norm: Mapping[str, tuple[Tensor, Tensor]]) -> Tensor:
        """``batch`` (B,) holding (B, T_o, ...) observation entries and (B, 3/4) goal entries;
        ``norm`` name -> (mean, std) -> (B, cond_dim)."""
        b, t_o = batch.batch_size[0], self.obs_horizon

        def z(key, name):
            mean, std = norm[name]
            return (batch.get(key) - mean) / std

        parts = [z(keys.Q, "q"), z(keys.QD, "qd"), z(keys.EE_POS, "ee_pos"),
                 batch.get(keys.EE_QUAT)]  # fmt: skip
        if self.image is not None:
            flat = [batch.get(k).flatten(0, 1) for k in IMAGE_KEYS]  # (B T_o, ...)
            img = self.image(image_stack(*flat, self.depth_max))
            parts.append(img.view(b, t_o, -1))
        if self.taxels is not None:
            f = batch.get(keys.TACTILE)
            parts.append(self.taxels(f.flatten(0, 1)).view(b, t_o, -1))
        per_step = torch.cat(parts, dim=-1)  # (B, T_o, d)
        mean, std = norm["ee_pos"]
        goal = batch.get(keys.GOAL_POS)
        offset = (goal - batch.get(keys.EE_POS)[:, -1]) / self.goal_scale
        goal_feat = [(goal - mean) / std, batch.get(keys.GOAL_QUAT), offset]
        return torch.cat([per_step.flatten(1), *goal_feat], dim=-1)


class _Net(nn.Module):
    """The trainable pair (kept together so the EMA copy mirrors both)."""

    def __init__(self, features: ObservationFeatures, unet: ConditionalUnet1D) -> None:
        super().__init__()
        self.features, self.unet = features, unet


def ema_decay(step: int, power: float = 0.75, inv_gamma: float = 1.0, max_value: float = 0.9999,
              min_value: float = 0.0) -> float:  # fmt: skip
    """EMA decay after ``step`` optimiser steps (the original's warm-up schedule):
    ``1 - (1 + s / inv_gamma)^-power`` with ``s = step - 1``, 0 for s <= 0, clipped.

    Examples:
        >>> ema_decay(1), round(ema_decay(11), 4)
        (0.0, 0.8344)
    """
    s = max(0, step - 1)
    if s <= 0:
        return 0.0
    return max(min_value, min(1.0 - (1.0 + s / inv_gamma) ** -power, max_value))


class DiffusionPolicy(pl.LightningModule):
    """Diffusion Policy over joint-velocity chunks (see the module docstring).

    Args:
        n_taxels: N_s, linked from the DataModule.
        image_size: (H, W) px, linked from the DataModule (None: no images).
        n_dof: joints; None: the length of ``qd_std`` (linked from the dataset statistics).
        qd_std: rad/s, used for the size only (statistics come from :meth:`set_stats`).
        obs_horizon: T_o (original 2).
        pred_horizon: T_p (original 16 at 10 Hz; see docs/baselines.md for ours).
        action_horizon: T_a, commands executed per chunk (original 8).
        use_images, use_tactile: modalities read.
        image_channels, image_dim, tactile_dim, taxel_channels: encoder sizes.
        down_dims, step_dim, kernel_size, groups: U-Net sizes.
        train_steps: K, DDPM steps (original 100); beta_schedule: original squaredcos_cap_v2.
        inference_steps: DDIM steps at inference.
        lr, betas, weight_decay, warmup_steps: AdamW and the cosine schedule's warm-up.
        use_ema, ema_power, ema_max: EMA of the weights.
        depth_max, goal_scale: feature scales (m).
        stats: dataset statistics (name -> {"mean", "std", "min", "max"}); None: taken from
            the DataModule when training starts.
    """

    def __init__(
        self,
        n_taxels: int | None = None,  # N_s
        image_size: tuple[int, int] | None = (64, 64),
        n_dof: int | None = None,  # n
        qd_std: list[float] | None = None,
        obs_horizon: int = 2,  # T_o
        pred_horizon: int = 32,  # T_p
        action_horizon: int = 8,  # T_a
        use_images: bool = True,
        use_tactile: bool = True,
        image_channels: tuple[int, ...] = (16, 32, 32),
        image_dim: int = 64,
        tactile_dim: int = 32,
        taxel_channels: int = 8,
        down_dims: tuple[int, ...] = (32, 64, 128),
        step_dim: int = 64,
        kernel_size: int = 5,
        groups: int = 8,
        train_steps: int = 100,  # K
        beta_schedule: str = "squaredcos_cap_v2",
        inference_steps: int = 10,
        lr: float = 1e-4,
        betas: tuple[float, float] = (0.95, 0.999),
        weight_decay: float = 1e-6,
        warmup_steps: int = 500,
        use_ema: bool = True,
        ema_power: float = 0.75,
        ema_max: float = 0.9999,
        depth_max: float = 2.0,  # m
        goal_scale: float = 0.1,  # m
        stats: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        super().__init__()
        if n_dof is None:
            if qd_std is None:
                raise ValueError("DiffusionPolicy needs n_dof (or qd_std, whose length gives it)")
            n_dof = len(qd_std)
        if n_taxels is None:
            raise ValueError("DiffusionPolicy needs n_taxels (the taxels of the robot's skin)")
        if not 1 <= action_horizon <= pred_horizon - obs_horizon + 1:
            raise ValueError(
                f"action_horizon T_a={action_horizon} must be in [1, T_p - T_o + 1] = "
                f"[1, {pred_horizon - obs_horizon + 1}]"
            )
        use_images = use_images and image_size is not None
        self.save_hyperparameters(ignore=["stats", "qd_std"])
        self.hparams.update(n_dof=n_dof, use_images=use_images)
        features = ObservationFeatures(n_dof, n_taxels, obs_horizon, use_images, use_tactile,
                                       image_channels, image_dim, tactile_dim, taxel_channels,
                                       depth_max, goal_scale)  # fmt: skip
        unet = ConditionalUnet1D(n_dof, features.cond_dim, down_dims, step_dim, kernel_size,
                                 groups)  # fmt: skip
        self.net = _Net(features, unet)
        self.ema = copy.deepcopy(self.net).requires_grad_(False) if use_ema else None
        self.n_dof, self.n_taxels = n_dof, n_taxels
        # normalisation buffers (filled by set_stats; saved in the checkpoint)
        for name, width in (("action", n_dof), ("q", n_dof), ("qd", n_dof), ("ee_pos", 3)):
            for f, v in (("mean", 0.0), ("std", 1.0), ("min", -1.0), ("max", 1.0)):
                self.register_buffer(f"{name}_{f}", torch.full((width,), v))
        self.register_buffer("fitted", torch.tensor(False))
        if stats is not None:
            self.set_stats(stats)
        self._schedulers()

    # ------------------------------------------------------------------ pieces
    def _schedulers(self) -> None:
        from diffusers import DDIMScheduler, DDPMScheduler

        hp = self.hparams
        common = dict(num_train_timesteps=hp.train_steps, beta_schedule=hp.beta_schedule,
                      clip_sample=True, prediction_type="epsilon")  # fmt: skip
        self.ddpm = DDPMScheduler(variance_type="fixed_small", **common)
        self.ddim = DDIMScheduler(set_alpha_to_one=True, steps_offset=0, **common)

    @property
    def in_keys(self) -> list:
        """Observation and goal entries read."""
        obs = list(LOW_DIM_KEYS) if self.hparams.use_tactile else list(LOW_DIM_KEYS[:-1])
        return obs + (list(IMAGE_KEYS) if self.hparams.use_images else []) + list(GOAL_KEYS)

    def set_stats(self, stats: Mapping[str, Mapping[str, Any]]) -> None:
        """Copy dataset statistics (name -> {"mean", "std", "min", "max"}) into the buffers."""
        for name in _STAT_NAMES:
            if name not in stats:
                raise KeyError(f"statistics have no {name!r} (have: {sorted(stats)})")
            for f in ("mean", "std", "min", "max"):
                buf = getattr(self, f"{name}_{f}")
                v = torch.as_tensor(stats[name][f], dtype=torch.float32).reshape(-1)
                if v.shape != buf.shape:
                    raise ValueError(f"statistic {name} {f} has shape {tuple(v.shape)}, "
                                     f"the policy expects {tuple(buf.shape)}")  # fmt: skip
                buf.copy_(v)
        self.fitted.fill_(True)

    def _norm(self) -> dict[str, tuple[Tensor, Tensor]]:
        return {n: (getattr(self, f"{n}_mean"), getattr(self, f"{n}_std").clamp_min(1e-3))
                for n in ("q", "qd", "ee_pos")}  # fmt: skip

    def _action_range(self) -> tuple[Tensor, Tensor]:
        lo, hi = self.action_min, self.action_max
        half = ((hi - lo) / 2).clamp_min(1e-3)
        return (hi + lo) / 2, half

    def normalize_actions(self, a: Tensor) -> Tensor:
        """rad/s (..., n) -> [-1, 1] by the per-joint min / max of the expert actions."""
        mid, half = self._action_range()
        return (a - mid) / half

    def unnormalize_actions(self, x: Tensor) -> Tensor:
        """[-1, 1] (..., n) -> rad/s."""
        mid, half = self._action_range()
        return x * half + mid

    def condition(self, batch: TensorDictBase, ema: bool = False) -> Tensor:
        """The conditioning vector (B, cond_dim) of a batch (see the data module's format)."""
        net = self.ema if (ema and self.ema is not None) else self.net
        return net.features(batch, self._norm())

    # ------------------------------------------------------------------ diffusion
    def loss(self, batch: TensorDictBase, generator: torch.Generator | None = None) -> Tensor:
        """DDPM epsilon-prediction loss of a batch (mean over B, T_p and n)."""
        x0 = self.normalize_actions(batch.get(keys.ACTION))  # (B, T_p, n)
        b = x0.shape[0]
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        k = torch.randint(0, self.hparams.train_steps, (b,), generator=generator,
                          device=x0.device)  # fmt: skip
        xk = self.ddpm.add_noise(x0, eps, k)
        pred = self.net.unet(xk, k, self.condition(batch))
        return F.mse_loss(pred, eps)

    @torch.no_grad()
    def sample(
        self,
        batch: TensorDictBase,
        steps: int | None = None,
        seed: int | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Draw action chunks (B, T_p, n) in rad/s by DDIM (eta = 0) with the EMA weights.

        Args:
            batch: (B,) observation history and goal.
            steps: DDIM steps (default: ``inference_steps``).
            seed / generator: the initial noise's random stream (same seed, same chunk).
        """
        if generator is None and seed is not None:
            generator = torch.Generator(device=self.device).manual_seed(seed)
        net = self.ema if self.ema is not None else self.net
        cond = net.features(batch, self._norm())
        b = cond.shape[0]
        x = torch.randn((b, self.hparams.pred_horizon, self.n_dof), generator=generator,
                        device=cond.device, dtype=cond.dtype)  # fmt: skip
        sched = self.ddim
        sched.set_timesteps(steps or self.hparams.inference_steps, device=cond.device)
        for k in sched.timesteps:
            eps = net.unet(x, k, cond)
            x = sched.step(eps, k, x, eta=0.0).prev_sample
        return self.unnormalize_actions(x.clamp(-1.0, 1.0))

    def executed(self, chunk: Tensor) -> Tensor:
        """The T_a commands of a chunk (..., T_p, n) that are executed: rows T_o-1 ..
        T_o-2+T_a (row T_o-1 is the current step)."""
        start = self.hparams.obs_horizon - 1
        return chunk[..., start : start + self.hparams.action_horizon, :]

    def example_batch(self, b: int = 1, image_size: tuple[int, int] | None = None) -> TensorDict:
        """A (b,) batch of zeros (unit quaternions) of the right shapes (tests, latency)."""
        t_o, n = self.hparams.obs_horizon, self.n_dof
        d = {keys.Q: torch.zeros(b, t_o, n), keys.QD: torch.zeros(b, t_o, n),
             keys.EE_POS: torch.zeros(b, t_o, 3), keys.EE_QUAT: torch.zeros(b, t_o, 4),
             keys.TACTILE: torch.zeros(b, t_o, self.n_taxels),
             keys.GOAL_POS: torch.zeros(b, 3), keys.GOAL_QUAT: torch.zeros(b, 4),
             keys.ACTION: torch.zeros(b, self.hparams.pred_horizon, n)}  # fmt: skip
        d[keys.EE_QUAT][..., 0] = 1.0
        d[keys.GOAL_QUAT][..., 0] = 1.0
        if self.hparams.use_images:
            h, w = image_size or tuple(self.hparams.image_size)
            d[keys.RGB] = torch.zeros(b, t_o, h, w, 3, dtype=torch.uint8)
            d[keys.DEPTH] = torch.ones(b, t_o, h, w)
            d[keys.PROXIMITY] = torch.zeros(b, t_o, h, w)
        return TensorDict(d, batch_size=[b], device=self.device)

    # ------------------------------------------------------------------ training
    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if not bool(self.fitted) and dm is not None and getattr(dm, "stats", None) is not None:
            self.set_stats(dm.stats)  # buffers of the module, outside both nets
        if stage == "fit" and not bool(self.fitted):
            raise ValueError(
                "DiffusionPolicy has no normalisation statistics: train with a DataModule "
                "that has `stats` (DiffusionPolicyDataModule) or pass stats="
            )
        if dm is not None:
            for name, want in (("obs_horizon", self.hparams.obs_horizon),
                               ("pred_horizon", self.hparams.pred_horizon)):  # fmt: skip
                got = getattr(dm, name, want)
                if got != want:
                    raise ValueError(f"data.{name} = {got} but model.{name} = {want}: set both "
                                     "to the same value")  # fmt: skip

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        loss = self.loss(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=batch.batch_size[0])
        return loss

    def on_train_batch_end(self, outputs, batch, batch_idx: int) -> None:
        if self.ema is None:
            return
        hp = self.hparams
        decay = ema_decay(self.global_step, hp.ema_power, 1.0, hp.ema_max)
        with torch.no_grad():
            for pe, p in zip(self.ema.parameters(), self.net.parameters(), strict=True):
                pe.lerp_(p.detach(), 1.0 - decay)
            for be, b in zip(self.ema.buffers(), self.net.buffers(), strict=True):
                be.copy_(b)

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        b = batch.batch_size[0]
        g = torch.Generator(device=self.device).manual_seed(batch_idx)
        self.log("val/loss", self.loss(batch, g), batch_size=b)
        # closed-form quality of what would be executed: sampled vs expert commands
        pred = self.executed(self.sample(batch, generator=g))
        true = self.executed(batch.get(keys.ACTION))
        self.log("val/action_rmse", (pred - true).pow(2).mean().sqrt(), batch_size=b)
        self.log("val/action_nmse", F.mse_loss(self.normalize_actions(pred),
                                               self.normalize_actions(true)), batch_size=b)

    def configure_optimizers(self):
        hp = self.hparams
        opt = torch.optim.AdamW(self.net.parameters(), lr=hp.lr, betas=tuple(hp.betas),
                                weight_decay=hp.weight_decay)  # fmt: skip
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warm = min(hp.warmup_steps, max(1, total // 10))

        def factor(step: int) -> float:  # linear warm-up, then cosine decay to 0
            if step < warm:
                return (step + 1) / warm
            return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warm) / max(1, total - warm))))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ------------------------------------------------------------------ checkpoints
    @classmethod
    def load(cls, path: str | Path, map_location: Any = "cpu") -> DiffusionPolicy:
        """A trained policy from a checkpoint (weights-only loading: no code runs), in eval
        mode. A slim checkpoint (:func:`slim_checkpoint`) holds only the EMA weights; they
        are loaded into both copies.

        Raises:
            FileNotFoundError, IsADirectoryError, ValueError: the file is missing, a
                directory, not a checkpoint, or not a Diffusion Policy checkpoint.
        """
        ckpt = read_checkpoint(path, "diffusion-policy checkpoint", map_location)
        hp = ckpt.get("hyper_parameters")
        if not isinstance(hp, dict) or "pred_horizon" not in hp or "down_dims" not in hp:
            raise ValueError(f"{path} is not a DiffusionPolicy checkpoint (hyper-parameters "
                             "missing or of another model)")  # fmt: skip
        # LightningCLI adds bookkeeping entries ("_class_path", ...): keep the arguments only
        accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
        model = cls(**{k: v for k, v in hp.items() if k in accepted})
        state = dict(ckpt["state_dict"])
        if model.ema is not None and not any(k.startswith("net.") for k in state):
            state.update({"net." + k[len("ema."):]: v for k, v in state.items()
                          if k.startswith("ema.")})  # fmt: skip
        model.load_state_dict(state)
        if not bool(model.fitted):
            raise ValueError(f"{path} holds a policy without normalisation statistics")
        return model.to(map_location if isinstance(map_location, str | torch.device)
                        else "cpu").eval()  # fmt: skip


def slim_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Copy a training checkpoint keeping the hyper-parameters, the normalisation buffers and
    the EMA weights only (what sampling uses; about half the size, cannot resume training)."""
    ckpt = read_checkpoint(src, "diffusion-policy checkpoint")
    state = {k: v for k, v in ckpt["state_dict"].items() if not k.startswith("net.")}
    if not any(k.startswith("ema.") for k in state):  # trained without EMA: keep the weights
        state = dict(ckpt["state_dict"])
    out = {k: ckpt[k] for k in ("hyper_parameters", "epoch", "global_step") if k in ckpt}
    out["state_dict"] = state
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(out, dst)
    return dst
