"""Behaviour-cloning samples for Diffusion Policy: observation histories and action chunks.

A sample is anchored at a *current* row ``t`` of an episode (every row that holds an executed
command, ``0 <= t <= rows - 2``) and holds

- the observation history ``o_{t-T_o+1..t}`` (T_o rows; rows before the episode's first are
  the first row repeated, as the original pads the start),
- the goal at row ``t``,
- the action chunk ``a_{t-T_o+1 .. t-T_o+T_p}`` (T_p rows, starting with the history's first
  row; rows before the first are the first action repeated, rows past the end are the final
  row's zero command, i.e. "stay at the goal", as the original pads the end).

Unlike :class:`tactic.data.datamodule.WindowDataset`, windows may hang over both episode
ends, so the approach to the goal (the last T_p rows) is trained on too.

Batch format (one TensorDict of batch size (B,)):

=======================================  ====================  ==============================
key                                      shape                 meaning
=======================================  ====================  ==============================
``keys.Q``, ``keys.QD``                  (B, T_o, n)           rad, rad/s
``keys.EE_POS`` / ``keys.EE_QUAT``       (B, T_o, 3) / (4)     m / (w, x, y, z)
``keys.TACTILE``                         (B, T_o, N_s)         N
``keys.RGB``                             (B, T_o, H, W, 3)     uint8 (with images)
``keys.DEPTH``, ``keys.PROXIMITY``       (B, T_o, H, W)        m, [0, 1] (with images)
``keys.GOAL_POS`` / ``keys.GOAL_QUAT``   (B, 3) / (B, 4)       goal pose at row t
``keys.ACTION``                          (B, T_p, n)           rad/s, the chunk
=======================================  ====================  ==============================
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torch.utils.data import DataLoader, Dataset, Sampler

from tactic import keys
from tactic.data.datamodule import EpisodeDataModule
from tactic.data.storage import EPISODES_DIR, TD_DIR, check_values, load_episode_td

log = logging.getLogger(__name__)
Tensor = torch.Tensor

# the per-step observation entries the policy reads (images only when the dataset has them)
LOW_DIM_KEYS = (keys.Q, keys.QD, keys.EE_POS, keys.EE_QUAT, keys.TACTILE)
IMAGE_KEYS = (keys.RGB, keys.DEPTH, keys.PROXIMITY)
GOAL_KEYS = (keys.GOAL_POS, keys.GOAL_QUAT)


def chunk_rows(t: int, rows: int, obs_horizon: int, pred_horizon: int) -> tuple[Tensor, Tensor]:
    """Row indices of the observation history (T_o,) and the action chunk (T_p,) at row ``t``
    of an episode of ``rows`` rows, clamped into the episode (the padding above).

    Examples:
        >>> o, a = chunk_rows(0, 5, 2, 4)
        >>> o.tolist(), a.tolist()
        ([0, 0], [0, 0, 1, 2])
        >>> chunk_rows(3, 5, 2, 4)[1].tolist()
        [2, 3, 4, 4]
    """
    first = t - obs_horizon + 1
    obs = torch.arange(first, t + 1).clamp(0, rows - 1)
    act = torch.arange(first, first + pred_horizon).clamp(0, rows - 1)
    return obs, act


class ChunkDataset(Dataset):
    """Samples of a dataset's episodes; item ``i`` is the ``i``-th (episode, current row).

    Args:
        root: dataset directory (already validated).
        names: episode directory names.
        rows: rows per episode.
        obs_horizon: T_o; pred_horizon: T_p.
        images: load RGB, depth and the proximity mask.
        stride: rows between anchors (1: every row).

    ``dataset.__getitems__(list)`` returns the collated (B,) TensorDict; every batch is
    checked for NaN / inf / |x| > 1e6 (:func:`~tactic.data.storage.check_values`).
    """

    def __init__(
        self,
        root: str | Path,
        names: Sequence[str],
        rows: Sequence[int],
        obs_horizon: int,
        pred_horizon: int,
        images: bool = True,
        stride: int = 1,
    ) -> None:
        self.root, self.names = Path(root), list(names)
        self.rows = np.asarray(rows, dtype=np.int64)
        self.obs_horizon, self.pred_horizon, self.images = obs_horizon, pred_horizon, images
        self.obs_keys = LOW_DIM_KEYS + (IMAGE_KEYS if images else ())
        anchors = [np.column_stack([np.full(len(r), e), r]) for e, n in enumerate(self.rows)
                   if len(r := np.arange(0, n - 1, stride))]  # fmt: skip
        self.index = np.concatenate(anchors) if anchors else np.zeros((0, 2), np.int64)
        self._tds: list[TensorDict] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_tds": None}  # workers re-open the memory maps

    def _episodes(self) -> list[TensorDict]:
        if self._tds is None:
            self._tds = [load_episode_td(self.root / EPISODES_DIR / n / TD_DIR, n)
                         for n in self.names]  # fmt: skip
        return self._tds

    def __len__(self) -> int:
        return len(self.index)

    def sample(self, episode: int, t: int) -> TensorDict:
        """The (unbatched) sample at row ``t`` of local episode ``episode``."""
        td = self._episodes()[episode]
        o, a = chunk_rows(t, int(self.rows[episode]), self.obs_horizon, self.pred_horizon)
        out = TensorDict({k: td.get(k)[o] for k in self.obs_keys}, batch_size=[])
        for k in GOAL_KEYS:
            out.set(k, td.get(k)[t].clone())
        out.set(keys.ACTION, td.get(keys.ACTION)[a])
        return out

    def __getitem__(self, i: int) -> TensorDict:
        e, t = self.index[i]
        return self.sample(int(e), int(t))

    def __getitems__(self, idx: list[int]) -> TensorDict:
        pairs = self.index[np.asarray(idx, dtype=np.int64)].tolist()
        batch = torch.stack([self.sample(e, t) for e, t in pairs])  # (B,)
        try:
            check_values(batch, "?")
        except Exception:  # name the episode: re-check the samples one by one
            for (e, t), s in zip(pairs, batch.unbind(0), strict=True):
                check_values(s, self.names[e], first_row=t)
            raise
        return batch


class _Shuffle(Sampler[int]):
    """A fresh permutation per epoch, depending only on (seed, epoch): reproducible order."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed, self.epoch = n, seed, 0

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[int]:
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
        self.epoch += 1
        return iter(order.tolist())


def _identity(x):
    return x


class DiffusionPolicyDataModule(EpisodeDataModule):
    """Expert episodes of an offline dataset as Diffusion Policy samples (behaviour cloning).

    Episodes are split into train / val as :class:`EpisodeDataModule` does (by episode, per
    kind); ``stats`` (normalisation) are computed over the selected kinds' episodes only, so
    the policy's action range is the expert's.

    Args:
        root: dataset directory.
        obs_horizon: T_o, observation rows per sample.
        pred_horizon: T_p, action rows per chunk.
        batch_size: samples per batch.
        val_fraction: fraction of the episodes held out.
        kinds: episode kinds (default: ``["expert"]``, behaviour cloning of the expert).
        images: serve RGB, depth and the proximity mask.
        stride: rows between training anchors.
        val_stride: rows between validation anchors.
        num_workers, seed, deep_check, worker_start: as :class:`EpisodeDataModule`.
    """

    DEFAULT_KINDS = ("expert",)  # kinds=None: behaviour cloning of the expert

    def __init__(
        self,
        root: str,
        obs_horizon: int = 2,  # T_o
        pred_horizon: int = 32,  # T_p
        batch_size: int = 64,  # B
        val_fraction: float = 0.1,
        kinds: list[str] | None = None,
        images: bool = True,
        stride: int = 1,
        val_stride: int = 4,
        num_workers: int = 0,
        seed: int = 0,
        deep_check: bool = False,
        worker_start: str | None = "fork",
    ) -> None:
        if obs_horizon < 1 or pred_horizon < obs_horizon:
            raise ValueError(
                f"need 1 <= obs_horizon <= pred_horizon, got T_o={obs_horizon}, "
                f"T_p={pred_horizon}"
            )
        self.obs_horizon, self.pred_horizon = obs_horizon, pred_horizon
        self.anchor_stride = stride
        super().__init__(root, context=obs_horizon, horizon=pred_horizon - obs_horizon,
                         batch_size=batch_size, val_fraction=val_fraction,
                         kinds=kinds or list(self.DEFAULT_KINDS), images=images, stride=stride,
                         val_stride=val_stride, num_workers=num_workers, seed=seed,
                         deep_check=deep_check, worker_start=worker_start)  # fmt: skip

    def _load_stats(self) -> dict:
        from tactic.data.stats import normalization_stats

        for name, td in zip(self.store.names, self.store.episodes, strict=True):
            check_values(td.select(*(k for k in td.keys(True, True) if k[0] != keys.OBS
                                     or k in LOW_DIM_KEYS)), name)  # fmt: skip
        raw = normalization_stats(self.store.episodes)
        fields = ("mean", "std", "min", "max")
        return {name: {f: torch.tensor(v[f], dtype=torch.float32) for f in fields}
                for name, v in raw.items()}  # fmt: skip

    def _chunks(self, episodes: list[int], stride: int) -> ChunkDataset:
        return ChunkDataset(self.root, [self.store.names[i] for i in episodes],
                            self.store.rows[episodes] if episodes else [], self.obs_horizon,
                            self.pred_horizon, self.images, stride)  # fmt: skip

    def setup(self, stage: str | None = None) -> None:
        self.train_set = self._chunks(self.train_episodes, self.anchor_stride)
        self.val_set = self._chunks(self.val_episodes, self.val_stride)

    def _chunk_loader(self, ds: ChunkDataset, sampler) -> DataLoader:
        import multiprocessing as mp

        ctx = None
        if self.num_workers > 0 and self.worker_start in mp.get_all_start_methods():
            ctx = mp.get_context(self.worker_start)
        return DataLoader(ds, batch_size=self.batch_size, sampler=sampler, collate_fn=_identity,
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
                          multiprocessing_context=ctx)  # fmt: skip

    def train_dataloader(self) -> DataLoader:
        if not hasattr(self, "train_set"):
            self.setup("fit")
        return self._chunk_loader(self.train_set, _Shuffle(len(self.train_set), self.seed))

    def val_dataloader(self) -> DataLoader:
        if not hasattr(self, "val_set"):
            self.setup("fit")
        return self._chunk_loader(self.val_set, list(range(len(self.val_set))))
