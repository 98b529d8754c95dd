"""Synthetic data and tiny checkpoints for tests, docs and benchmarks (no simulator needed).

:class:`SyntheticWindowDataModule` serves the batch format of the real Maze DataModule: a
TensorDict with batch size (B, T), T = L + H, holding ``keys.RGB`` uint8 (B, T, H, W, 3),
``keys.DEPTH`` (B, T, H, W) m, ``keys.PROXIMITY`` (B, T, H, W) in [0, 1], ``keys.TACTILE``
(B, T, n_taxels) N, ``keys.Q``/``keys.QD`` (B, T, n_dof) and ``keys.ACTION`` (B, T, n_dof) rad/s,
the action at index t executed after observation t. It exposes ``stats``, ``image_size``,
``n_dof`` and ``n_taxels`` like the real one. The sizes default to the Kinova Gen3 (7 joints)
with its 22-taxel skin, the robot of the shipped checkpoints.

The toy world is a deterministic function of the joints, so it is learnable: q integrates
the actions; the images show a blob whose position and colour follow q; taxel k is pressed
when joint k mod n_dof passes a threshold.

Examples:
    >>> from tactic import keys
    >>> b = synthetic_batch(2, 5, image_size=16, n_dof=6, n_taxels=10)
    >>> tuple(b.batch_size), tuple(b[keys.TACTILE].shape), tuple(b[keys.ACTION].shape)
    ((2, 5), (2, 5, 10), (2, 5, 6))
"""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import torch
from tensordict import TensorDict
from torch.utils.data import DataLoader, Dataset

from tactic import keys

__all__ = [
    "DT", "GEN3_DOF", "GEN3_TAXELS", "SyntheticWindowDataModule", "quiet_trainer",
    "synthetic_batch", "tiny_vjepa_ac", "tiny_world_model", "window_stats", "write_tiny_dinov3",
    "write_tiny_vjepa2",
]  # fmt: skip

DT = 0.1  # s, a coarser step than the real 40 Hz so that windows change visibly
GEN3_DOF = 7  # joints of the Kinova Gen3, the robot of the shipped checkpoints
GEN3_TAXELS = 22  # taxels of its skin


def synthetic_batch(
    batch: int = 4,
    steps: int = 11,
    image_size: int = 16,
    seed: int = 0,
    dt: float = DT,
    n_dof: int = GEN3_DOF,
    n_taxels: int = GEN3_TAXELS,
) -> TensorDict:
    """A (batch, steps) TensorDict of toy episodes in the world-model batch format.

    ``dt`` s per step; ``n_dof`` joints (actions rad/s) and ``n_taxels`` taxels (forces, N).
    """
    g = torch.Generator().manual_seed(seed)
    n, S = n_dof, image_size
    q0 = torch.rand(batch, 1, n, generator=g) * 2 - 1  # rad
    # smooth actions: a per-window drift plus small noise, rad/s
    a = 1.5 * torch.randn(batch, 1, n, generator=g) + 0.3 * torch.randn(
        batch, steps, n, generator=g
    )
    q = q0 + dt * torch.cat([torch.zeros(batch, 1, n), torch.cumsum(a[:, :-1], 1)], dim=1)
    qd = torch.cat([torch.zeros(batch, 1, n), a[:, :-1]], dim=1)  # velocity reached after a_{t-1}
    # images: a Gaussian blob at (u, v) = f(q0, q1), colour from q2
    u = (torch.tanh(q[..., 0]) * 0.35 + 0.5) * (S - 1)
    v = (torch.tanh(q[..., 1]) * 0.35 + 0.5) * (S - 1)
    r = torch.arange(S, dtype=torch.float32)
    yy, xx = torch.meshgrid(r, r, indexing="ij")
    d2 = (xx - u[..., None, None]) ** 2 + (yy - v[..., None, None]) ** 2
    blob = torch.exp(-d2 / (0.02 * S * S))  # (B, T, S, S)
    s2 = torch.sigmoid(q[..., 2])
    col = torch.stack([s2, 1 - s2, torch.full_like(s2, 0.5)], -1)
    rgb = (255 * blob[..., None] * col[..., None, None, :]).round().clamp(0, 255).to(torch.uint8)
    depth = 1.8 - 0.4 * blob  # m
    # taxel k pressed when joint k mod n (sign alternating) passes 0.3 rad; 10 N per 0.1 rad
    idx = torch.arange(n_taxels) % n
    sign = 1.0 - 2.0 * (torch.arange(n_taxels) % 2)
    force = (100.0 * (sign * q[..., idx] - 0.3)).clamp_min(0.0)  # (B, T, n_taxels) N
    near = (force.amax(-1) > 0).float()  # the mask lights the blob when any taxel is pressed
    mask = (blob * (0.3 + 0.7 * near[..., None, None])).clamp(0, 1)
    return TensorDict(
        {
            keys.RGB: rgb, keys.DEPTH: depth, keys.PROXIMITY: mask, keys.TACTILE: force,
            keys.Q: q, keys.QD: qd, keys.ACTION: a,
        },
        batch_size=[batch, steps],
    )  # fmt: skip


def window_stats(td: TensorDict) -> dict:
    """Mean/std of action, q, qd and tactile over all steps: {name: {"mean", "std"}} (tensors)."""
    out = {}
    for name, key in (("action", keys.ACTION), ("q", keys.Q), ("qd", keys.QD),
                      ("tactile", keys.TACTILE)):  # fmt: skip
        x = td.get(key).reshape(-1, td.get(key).shape[-1])
        out[name] = {"mean": x.mean(0), "std": x.std(0)}
    return out


class _Windows(Dataset):
    def __init__(self, td: TensorDict) -> None:
        self.td = td

    def __len__(self) -> int:
        return self.td.batch_size[0]

    def __getitem__(self, i: int) -> TensorDict:
        return self.td[i]

    def __getitems__(self, idx: list[int]) -> TensorDict:  # batched fetch: one indexing op
        return self.td[torch.as_tensor(idx)]


def _identity(x):
    return x


class SyntheticWindowDataModule(pl.LightningDataModule):
    """Toy windows in the world-model batch format, with ``stats``, ``image_size`` and sizes.

    Args:
        n_train, n_val: windows per split (validation windows come from other seeds).
        batch_size: windows per batch.
        context, horizon: L and H; windows hold T = L + H steps.
        image_size: square images, px.
        seed: generator seed.
        n_dof, n_taxels: joints and taxels of the toy robot.
    """

    def __init__(
        self,
        n_train: int = 64,
        n_val: int = 16,
        batch_size: int = 8,
        context: int = 3,  # L
        horizon: int = 8,  # H
        image_size: int = 16,
        seed: int = 0,
        n_dof: int = GEN3_DOF,
        n_taxels: int = GEN3_TAXELS,
    ) -> None:
        super().__init__()
        self.batch_size, self.context, self.horizon = batch_size, context, horizon
        self.n_dof, self.n_taxels = n_dof, n_taxels
        T = context + horizon
        sizes = {"n_dof": n_dof, "n_taxels": n_taxels}
        self.train_td = synthetic_batch(n_train, T, image_size, seed, **sizes)
        self.val_td = synthetic_batch(n_val, T, image_size, seed + 10_000, **sizes)
        self.stats = window_stats(self.train_td)
        self.image_size = (image_size, image_size)

    def train_dataloader(self) -> DataLoader:
        g = torch.Generator().manual_seed(0)
        return DataLoader(_Windows(self.train_td), batch_size=self.batch_size, shuffle=True,
                          collate_fn=_identity, generator=g)  # fmt: skip

    def val_dataloader(self) -> DataLoader:
        return DataLoader(_Windows(self.val_td), batch_size=self.batch_size, collate_fn=_identity)


def write_tiny_dinov3(
    path: str | Path, hidden: int = 32, layers: int = 2, registers: int = 2
) -> Path:
    """Write a randomly initialised DINOv3 ViT (patch 16) in Hugging Face format to ``path``.

    Same files as ``facebook/dinov3-vits16-pretrain-lvd1689m`` (config.json, model.safetensors),
    so it exercises the same loading code as the real weights.
    """
    from tactic.models.encoders import import_transformers

    tf = import_transformers()
    torch.manual_seed(0)
    cfg = tf.DINOv3ViTConfig(
        hidden_size=hidden, num_hidden_layers=layers, num_attention_heads=2,
        intermediate_size=2 * hidden, patch_size=16, num_register_tokens=registers,
    )  # fmt: skip
    tf.utils.logging.disable_progress_bar()
    tf.DINOv3ViTModel(cfg).save_pretrained(str(path))
    return Path(path)


def quiet_trainer(**kw) -> pl.Trainer:
    """A CPU Trainer without logger, checkpoints, progress bar or summary (tests, benchmarks)."""
    return pl.Trainer(
        accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, **kw,
    )  # fmt: skip


def tiny_world_model(dm: SyntheticWindowDataModule, **overrides):
    """A :attr:`WorldModel.TINY` model with the DataModule's statistics, sizes and image size."""
    from tactic.models.world_model import WorldModel

    st = dm.stats
    return WorldModel(
        **{**WorldModel.TINY, "n_dof": dm.n_dof, "n_taxels": dm.n_taxels, **overrides},
        image_size=dm.image_size, action_mean=st["action"]["mean"],
        action_std=st["action"]["std"], qd_std=st["qd"]["std"],
    )  # fmt: skip


def write_tiny_vjepa2(path: str | Path, seed: int = 0, **config) -> Path:
    """Write a randomly initialised V-JEPA 2 (:attr:`VJEPA2Encoder.TINY`, with ``config``
    overrides) in Hugging Face format to ``path``: the files of ``facebook/vjepa2-vitg-fpc64-256``
    (config.json, model.safetensors), so it exercises the loading code of the real weights."""
    from tactic.models.vjepa import VJEPA2Encoder, import_vjepa2

    tf = import_vjepa2()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = tf.VJEPA2Model(tf.VJEPA2Config(**{**VJEPA2Encoder.TINY, **config}))
    tf.utils.logging.disable_progress_bar()
    model.save_pretrained(str(path))
    return Path(path)


def tiny_vjepa_ac(n_dof: int = GEN3_DOF, stats: dict | None = None, **overrides):
    """A :attr:`VJEPA2AC.TINY` predictor on the tiny encoder (random, frozen); ``stats``: a
    DataModule's statistics (action mean and std)."""
    from tactic.models.vjepa import VJEPA2Encoder
    from tactic.models.vjepa_ac import VJEPA2AC

    kw = dict(VJEPA2AC.TINY, n_dof=n_dof, encoder_config=dict(VJEPA2Encoder.TINY),
              context=2, horizon=4)  # fmt: skip
    if stats is not None:
        kw.update(action_mean=stats["action"]["mean"].tolist(),
                  action_std=stats["action"]["std"].tolist())  # fmt: skip
    return VJEPA2AC(**{**kw, **overrides})


def tiny_dino_wm(**overrides):
    """A :attr:`DinoWM.TINY` world model on the tiny DINOv2 encoder (random, frozen), 7 joints."""
    from tactic.models.dino import DinoEncoder
    from tactic.models.dino_wm import DinoWM

    kw = dict(DinoWM.TINY, n_dof=7, encoder_config=dict(DinoEncoder.TINY), context=2, horizon=3)
    return DinoWM(**{**kw, **overrides})


def granular_window_batch(
    B: int = 2, T: int = 5, n_particles: int = 20, size: int = 32, seed: int = 0
):
    """A (B, T) window of rows as EpisodeDataModule gives them for Granular: images, joints,
    actions and the stored sphere centres; the particles drift with the first joint's action so
    that there is something to learn."""
    from tensordict import TensorDict

    from tactic import keys

    g = torch.Generator().manual_seed(seed)
    td = TensorDict({}, batch_size=[B, T])
    td.set(keys.RGB, torch.randint(0, 256, (B, T, size, size, 3), generator=g, dtype=torch.uint8))
    a = 0.3 * torch.randn(B, T, 7, generator=g)
    td.set(keys.ACTION, a)
    td.set(keys.Q, torch.cumsum(0.025 * a, 1))
    base = torch.rand(B, 1, n_particles, 3, generator=g) * torch.tensor([0.4, 0.5, 0.0])
    base = base + torch.tensor([0.32, -0.25, 0.01])
    shift = torch.zeros(B, T, 1, 3)
    shift[..., 0] = torch.cumsum(0.01 * a[..., :1], 1)
    td.set(keys.PARTICLES, base + shift)
    return td
