"""Shared plumbing of the offline model-based RL baselines (TD-MPC2, DreamerV3).

Three pieces, each usable on its own:

- **Reward relabelling** (:class:`RewardConfig`, :func:`transition_rewards`): the stored
  episodes carry no reward, so one is computed from the task's own success and progress
  definition (docs/baselines.md, "Reward"). For the transition ``(o_t, a_t) -> o_{t+1}``::

      r_t = - w_dist * d_{t+1} - w_rot * theta_{t+1} + r_success * s_{t+1}
            - w_force * 1[max_k f_{k,t+1} > F_safe]

  with ``d`` the end-effector distance to the goal position (m), ``theta`` the geodesic
  angle to the goal orientation (rad), ``s`` the task's success flag (both tolerances met)
  and ``f`` the taxel forces (N). ``terminated_t = s_{t+1}``: success ends a Maze episode;
  the time limit only truncates it (bootstrapping continues there).
- **Sequences** (:class:`SequenceDataModule`): windows of ``H + 1`` rows of one episode,
  served as TensorDicts (B, H + 1) with the observation, goal and action of every row and
  ``keys.REWARD`` / ``keys.TERMINATED`` of the transition leaving it (the last row's are
  zero: no transition leaves it inside the window).
- **Observation encoder** (:class:`OfflineObservationEncoder`): proprioception, taxels,
  RGB-D + proximity mask images and the goal -> one feature vector. The torchrl baselines
  take a flat observation tensor, so an observation is packed into one vector
  (:class:`ObservationLayout`) and unpacked inside the encoder.

Examples:
    >>> import torch
    >>> from tactic.baselines.offline import RewardConfig, transition_rewards
    >>> progress = torch.tensor([[0.5, 0, 0, 0, 1.0], [0.03, 0, 0, 0, 0.1]])  # (T=2, 5)
    >>> success = torch.tensor([[False], [True]])
    >>> tactile = torch.tensor([[0.0, 1.0], [20.0, 0.0]])
    >>> r, term = transition_rewards(progress, success, tactile, RewardConfig(f_safe=15.0))
    >>> r.squeeze(-1), term.squeeze(-1)  # one transition: row 0 -> row 1
    (tensor([9.4500]), tensor([True]))
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.data.datamodule import EpisodeDataModule, WindowDataset
from tactic.data.schema import PROGRESS
from tactic.models.encoders import ProprioEncoder, TaxelEncoder

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- rewards
@dataclass
class RewardConfig:
    """Weights of the relabelled reward (docs/baselines.md, "Reward")."""

    w_dist: float = 1.0  # 1/m, dense term on the end-effector distance to the goal
    w_rot: float = 0.2  # 1/rad, dense term on the orientation error (0.35 rad ~ 7 cm)
    success_bonus: float = 10.0  # paid once, on the transition that reaches the goal
    w_force: float = 0.5  # per step with any taxel above F_safe
    f_safe: float = 15.0  # F_safe, N (the dataset's metadata gives the task's)


def transition_rewards(
    progress: Tensor, success: Tensor, tactile: Tensor, cfg: RewardConfig
) -> tuple[Tensor, Tensor]:
    """Rewards and terminations of the transitions of a sequence of stored rows.

    Args:
        progress: (..., T, 5) progress variables xi (``schema.PROGRESS``): [0] distance to
            the goal position, m; [4] orientation error, rad.
        success: (..., T, 1) bool, the task's success flag of each row.
        tactile: (..., T, n_taxels) taxel forces, N.
        cfg: weights.

    Returns:
        ``reward`` (..., T - 1, 1) float32 and ``terminated`` (..., T - 1, 1) bool of the
        transitions row t -> row t + 1 (computed from row t + 1).
    """
    nxt = slice(1, None)
    dist = progress[..., nxt, 0:1]
    rot = progress[..., nxt, 4:5]
    s = success[..., nxt, :].to(progress.dtype)
    over = (tactile[..., nxt, :].amax(-1, keepdim=True) > cfg.f_safe).to(progress.dtype)
    reward = (
        -cfg.w_dist * dist - cfg.w_rot * rot + cfg.success_bonus * s - cfg.w_force * over
    )
    return reward.to(torch.float32), success[..., nxt, :].to(torch.bool)


# ----------------------------------------------------------------------------- sequences
SEQUENCE_KEYS = (
    keys.Q, keys.QD, keys.TACTILE, keys.EE_POS, keys.EE_QUAT,
    keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q, keys.ACTION,
)  # fmt: skip
SEQUENCE_IMAGE_KEYS = (keys.RGB, keys.DEPTH, keys.PROXIMITY)


class SequenceDataset(WindowDataset):
    """:class:`~tactic.data.datamodule.WindowDataset` windows with relabelled rewards.

    Items are (H + 1,) TensorDicts, batches (B, H + 1), holding :data:`SEQUENCE_KEYS` (and
    the images), ``schema.EPISODE`` / ``schema.STEP``, and per row ``keys.REWARD`` (1,)
    float32 and ``keys.TERMINATED`` (1,) bool of the transition leaving the row (zero on the
    last row). Segmentation, info flags and progress are dropped after relabelling.
    """

    def __init__(self, *args, reward: RewardConfig, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.reward = reward

    def _finish(self, td: TensorDict, episodes, starts) -> TensorDict:
        td = super()._finish(td, episodes, starts)
        r, term = transition_rewards(
            td.get(PROGRESS), td.get(keys.SUCCESS), td.get(keys.TACTILE), self.reward
        )
        pad = [0, 0, 0, 1]  # one zero row at the end of the time dimension
        keep = list(SEQUENCE_KEYS) + (list(SEQUENCE_IMAGE_KEYS) if self.images else [])
        from tactic.data.schema import EPISODE, STEP

        out = td.select(*keep, EPISODE, STEP)
        out.set(keys.REWARD, torch.nn.functional.pad(r, pad))
        out.set(keys.TERMINATED, torch.nn.functional.pad(term, pad))
        return out


class SequenceDataModule(EpisodeDataModule):
    """Sequences of ``horizon + 1`` rows of an offline dataset, with relabelled rewards.

    An :class:`~tactic.data.datamodule.EpisodeDataModule` with ``context = 1`` (so a window
    is ``T = H + 1`` rows) whose datasets are :class:`SequenceDataset`. Every episode kind is
    used by default (expert and random play: offline RL learns values from both).

    Args:
        root: dataset directory.
        horizon: H, transitions per sequence (TD-MPC2: 3).
        batch_size: sequences per batch.
        reward: reward weights; ``f_safe`` None takes the dataset's F_safe.
        (the rest as :class:`~tactic.data.datamodule.EpisodeDataModule`)

    Examples:
        >>> dm = SequenceDataModule("data/maze_v1_40", horizon=3)  # doctest: +SKIP
        >>> next(iter(dm.train_dataloader())).batch_size  # doctest: +SKIP
        torch.Size([256, 4])
    """

    def __init__(
        self,
        root: str,
        horizon: int = 3,  # H
        batch_size: int = 256,  # B
        val_fraction: float = 0.1,
        kinds: list[str] | None = None,
        images: bool = True,
        stride: int = 1,
        val_stride: int | None = None,
        num_workers: int = 0,
        seed: int = 0,
        w_dist: float = RewardConfig.w_dist,
        w_rot: float = RewardConfig.w_rot,
        success_bonus: float = RewardConfig.success_bonus,
        w_force: float = RewardConfig.w_force,
        f_safe: float | None = None,  # N; None: the dataset's F_safe
    ) -> None:
        super().__init__(
            root, context=1, horizon=horizon, batch_size=batch_size, val_fraction=val_fraction,
            kinds=kinds, images=images, stride=stride, val_stride=val_stride,
            num_workers=num_workers, seed=seed,
        )  # fmt: skip
        if f_safe is None:
            f_safe = float(self.store.meta["control"]["f_safe_N"])
        self.reward = RewardConfig(w_dist, w_rot, success_bonus, w_force, f_safe)

    @property
    def qd_max(self) -> list[float]:
        """(n,) joint speed limits of the dataset's robot, rad/s (the action scale).

        From the metadata; datasets whose metadata lacks them get the named robot's.
        """
        robot = self.store.meta["robot"]
        if "qd_max" in robot:
            return [float(v) for v in robot["qd_max"]]
        from tactic.robots import load_robot

        return load_robot(robot["name"]).qd_max.tolist()

    @property
    def reward_config(self) -> dict:
        """The reward weights as a dict (stored in the trained model's hyper-parameters)."""
        return asdict(self.reward)

    def _dataset(self, episodes: list[int]) -> SequenceDataset:
        return SequenceDataset(
            self.root,
            [self.store.names[i] for i in episodes],
            [self.episode_ids[i] for i in episodes],
            self.store.rows[episodes] if episodes else [],
            self.window,
            self.images,
            reward=self.reward,
        )


# ----------------------------------------------------------------------------- packing
@dataclass(frozen=True)
class ObservationLayout:
    """Order and sizes of the entries packed into one flat observation vector.

    The flat vector is ``[q, qd, tactile, ee_pos, ee_quat, goal_pos, goal_quat, rgb, depth,
    mask]`` (images flattened row-major, RGB as 0..255 floats; image entries only with
    ``image_size``). ``dim`` is its length.
    """

    n_dof: int
    n_taxels: int
    image_size: tuple[int, int] | None = None

    @property
    def entries(self) -> list[tuple[tuple[str, str], tuple[int, ...]]]:
        out = [
            (keys.Q, (self.n_dof,)), (keys.QD, (self.n_dof,)), (keys.TACTILE, (self.n_taxels,)),
            (keys.EE_POS, (3,)), (keys.EE_QUAT, (4,)), (keys.GOAL_POS, (3,)),
            (keys.GOAL_QUAT, (4,)),
        ]  # fmt: skip
        if self.image_size is not None:
            h, w = self.image_size
            out += [(keys.RGB, (h, w, 3)), (keys.DEPTH, (h, w)), (keys.PROXIMITY, (h, w))]
        return out

    @property
    def dim(self) -> int:
        return sum(_numel(s) for _, s in self.entries)

    def pack(self, td: TensorDictBase) -> Tensor:
        """``td`` with batch dims (...) holding the entries -> flat (..., dim) float32."""
        bs = td.batch_size
        parts = [td.get(k).to(torch.float32).reshape(*bs, -1) for k, _ in self.entries]
        return torch.cat(parts, dim=-1)

    def unpack(self, x: Tensor) -> dict[tuple[str, str], Tensor]:
        """Flat (..., dim) -> key -> (..., *shape) views."""
        if x.shape[-1] != self.dim:
            raise ValueError(f"packed observation has {x.shape[-1]} values, layout {self.dim}")
        out, i = {}, 0
        for k, s in self.entries:
            n = _numel(s)
            out[k] = x[..., i : i + n].unflatten(-1, s)
            i += n
        return out


def _numel(shape: Sequence[int]) -> int:
    n = 1
    for s in shape:
        n *= int(s)
    return n


# ----------------------------------------------------------------------------- encoder
class ShiftAug(nn.Module):
    """Random shift of images by up to ``pad`` px (replicate padding), in training only.

    The image augmentation TD-MPC2 and DrQ use on pixel observations.
    """

    def __init__(self, pad: int = 4) -> None:
        super().__init__()
        self.pad = pad

    def forward(self, x: Tensor) -> Tensor:
        """(N, C, H, W) -> (N, C, H, W)."""
        if not self.training or self.pad == 0:
            return x
        n, _, h, w = x.shape
        if h != w:
            raise ValueError(f"ShiftAug takes square images, got {h} x {w} (set shift=0)")
        x = nn.functional.pad(x, (self.pad,) * 4, mode="replicate")
        # integer shifts via an affine grid (one gather for the batch, no per-sample loop)
        eps = 1.0 / (h + 2 * self.pad)
        ar = torch.linspace(-1 + eps, 1 - eps, h + 2 * self.pad, device=x.device)[:h]
        ar = ar.to(x.dtype)
        base = torch.stack(torch.meshgrid(ar, ar, indexing="xy"), dim=-1)[None]  # (1, h, w, 2)
        shift = torch.randint(0, 2 * self.pad + 1, (n, 1, 1, 2), device=x.device).to(x.dtype)
        grid = base + shift * 2.0 / (h + 2 * self.pad)
        return nn.functional.grid_sample(x, grid, padding_mode="zeros", align_corners=False)


class ImageEncoder(nn.Module):
    """RGB-D + proximity mask (5 channels) -> features: TD-MPC2's 4-layer CNN.

    Convolutions 7/2, 5/2, 3/2, 3/1 with ReLU and ``channels`` filters, flattened (TD-MPC2's
    pixel encoder). Inputs: ``rgb`` (N, H, W, 3) 0..255, ``depth`` (N, H, W) m, ``mask``
    (N, H, W) in [0, 1]; RGB is scaled to [-0.5, 0.5], depth divided by ``depth_max``.
    """

    def __init__(
        self, image_size: Sequence[int], channels: int = 32, depth_max: float = 2.0,
        shift: int = 4,
    ) -> None:  # fmt: skip
        super().__init__()
        self.depth_max = depth_max
        self.aug = ShiftAug(shift)
        self.net = nn.Sequential(
            nn.Conv2d(5, channels, 7, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 5, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=1), nn.Flatten(),
        )  # fmt: skip
        with torch.no_grad():
            self.out_dim = int(self.net(torch.zeros(1, 5, *image_size)).shape[-1])

    def forward(self, rgb: Tensor, depth: Tensor, mask: Tensor) -> Tensor:
        x = torch.cat(
            [rgb.permute(0, 3, 1, 2) / 255.0 - 0.5,
             (depth / self.depth_max).clamp(0, 1)[:, None] - 0.5, mask.clamp(0, 1)[:, None] - 0.5],
            dim=1,
        )  # fmt: skip  (N, 5, H, W)
        return self.net(self.aug(x))


class OfflineObservationEncoder(nn.Module):
    """Packed observation (..., layout.dim) -> features (..., out_dim).

    ``concat(ImageEncoder(rgb, depth, mask), TaxelEncoder(f), ProprioEncoder(q, qd),
    goal)``, with ``goal = [p_goal - p_ee, p_ee, quat_ee, quat_goal]`` (m, unit quaternions)
    and the taxel and proprio encoders of :mod:`tactic.models.encoders`. The baseline's own
    head (TD-MPC2's SimNorm projection, DreamerV3's posterior) follows it.

    Args:
        layout: the packed vector's layout (its ``image_size`` None: no image encoder).
        image_channels: CNN filters.
        tactile_dim, proprio_dim: taxel and proprio embedding widths.
        qd_std: (n,) joint-speed scale, rad/s (None: unit).
        shift: random-shift augmentation of the images in training, px.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        image_channels: int = 32,
        tactile_dim: int = 48,
        proprio_dim: int = 48,
        qd_std: Sequence[float] | None = None,
        shift: int = 4,
    ) -> None:
        super().__init__()
        self.layout = layout
        self.images = (
            ImageEncoder(layout.image_size, image_channels, shift=shift)
            if layout.image_size is not None
            else None
        )
        self.taxels = TaxelEncoder(tactile_dim, layout.n_taxels)
        self.proprio = ProprioEncoder(proprio_dim, n_dof=layout.n_dof, qd_std=qd_std)
        self.goal_dim = 14
        self.out_dim = (
            (self.images.out_dim if self.images is not None else 0)
            + tactile_dim + proprio_dim + self.goal_dim
        )  # fmt: skip

    def forward(self, x: Tensor) -> Tensor:
        bs = x.shape[:-1]
        o = self.layout.unpack(x.reshape(-1, x.shape[-1]))
        p_ee, p_goal = o[keys.EE_POS], o[keys.GOAL_POS]
        parts = []
        if self.images is not None:
            parts.append(self.images(o[keys.RGB], o[keys.DEPTH], o[keys.PROXIMITY]))
        parts += [
            self.taxels(o[keys.TACTILE]),
            self.proprio(o[keys.Q], o[keys.QD]),
            torch.cat([p_goal - p_ee, p_ee, o[keys.EE_QUAT], o[keys.GOAL_QUAT]], dim=-1),
        ]
        return torch.cat(parts, dim=-1).reshape(*bs, -1)



class OfflineCheckpointMixin:
    """Checkpoint handling shared by the offline baselines' LightningModules.

    The reward relabelling of the DataModule is recorded in the hyper-parameters when
    training starts; checkpoints carry the model's name and format and are checked on load
    (architecture fields against ``NON_ARCH``, the fields that may differ); :meth:`load`
    reads weights only, in eval mode. A subclass sets ``NON_ARCH``.
    """

    NON_ARCH: frozenset[str] = frozenset()

    def on_fit_start(self) -> None:
        dm = getattr(self.trainer, "datamodule", None)
        if self.hparams.reward_config is None and hasattr(dm, "reward_config"):
            self.hparams["reward_config"] = dm.reward_config  # recorded in the checkpoint

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        from tactic.models.world_model import CHECKPOINT_FORMAT

        checkpoint["tactic"] = {"model": type(self).__name__, "format": CHECKPOINT_FORMAT}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        from tactic.models.world_model import check_checkpoint

        check_checkpoint(checkpoint, type(self).__name__, self.hparams, self.NON_ARCH)

    @classmethod
    def load(cls, path: str | Path, map_location: Any = "cpu", **overrides: Any):
        """Load a checkpoint (weights only, no code runs) in eval mode.

        Raises:
            FileNotFoundError, IsADirectoryError, ValueError: the file is missing, a
                directory, empty or unreadable, or holds another model or configuration.
        """
        from tactic.models.world_model import load_checked

        return load_checked(cls, path, map_location, cls.NON_ARCH, **overrides)

def dataset_layout(root: str | Path) -> ObservationLayout:
    """The :class:`ObservationLayout` of a dataset's rows (sizes from its metadata)."""
    import json

    meta = json.loads((Path(root) / "metadata.json").read_text())
    size = tuple(meta["image_size"]) if meta.get("images") else None
    return ObservationLayout(meta["robot"]["n_dof"], meta["robot"]["n_taxels"], size)


def load_for_task(cls, path: str | Path | None, role: str, task=None):
    """Load a baseline checkpoint (``cls.load``) for ``role`` (a key of
    :data:`tactic.checkpoints.SHIPPED`, also its ``configs/maze/<role>.yaml`` and its
    ``tactic eval --<role>`` option) and check it against the task's robot. Without a path
    the file is looked up in the task's checkpoint subfolder (``task.checkpoints``).

    Raises:
        FileNotFoundError: no checkpoint (the message says where it was looked for and how to
            train one).
        ValueError: the checkpoint was trained for another joint count, skin or speed limits.
    """
    from tactic.checkpoints import resolve_checkpoint
    from tactic.robots import DEFAULT_ROBOT, load_robot

    group = task.checkpoints if task is not None else None  # the task's model subfolder
    try:
        path = resolve_checkpoint(path, role, group=group)
    except FileNotFoundError as e:
        if path is not None:
            raise
        raise FileNotFoundError(
            f"{e}. One model: `tactic fit --config configs/maze/{role}.yaml "
            f"--data.init_args.root <dataset>`, then pass it (`tactic eval --{role} <ckpt>`)"
        ) from None
    model = cls.load(path)
    if task is not None:
        robot = load_robot(task.robot or DEFAULT_ROBOT, skin=task.skin)
        if model.hparams.n_taxels != task.n_taxels or model.n_dof != task.n_dof:
            raise ValueError(
                f"{role} checkpoint {path} was trained for {model.n_dof} joints and "
                f"{model.hparams.n_taxels} taxels; task {task.name} has {task.n_dof} joints "
                f"and {task.n_taxels} taxels (skin {task.skin})"
            )
        if not torch.allclose(model.qd_max, robot.qd_max.to(torch.float32)):
            raise ValueError(
                f"{role} checkpoint {path} scales actions by qd_max {model.qd_max.tolist()}, "
                f"the task's robot has {robot.qd_max.tolist()}"
            )
    return model
