"""Windows of stored episodes for offline training: a Dataset, samplers, a DataModule.

Under DDP (``tactic fit --trainer.strategy=ddp --trainer.devices=N``) every rank draws a
disjoint shard of the one epoch order that ``(seed, epoch)`` determines, all shards of one
length (:func:`shard`); the samplers do this themselves, so Lightning keeps them.

A *window* is ``T = L + H`` consecutive rows of one episode (paper: L = 3 context steps,
H = 8 prediction steps), starting anywhere from row 0 to row ``rows - T``: windows never
cross an episode boundary. Row ``t`` of a window holds observation ``o_t`` and the command
``a_t`` executed after it (see :mod:`tactic.data.schema`); a world model reads
``obs[:, :L]``, ``action[:, L-1:T-1]`` and predicts ``obs[:, L:]``. The last row's action is
never needed by that split; it is the zero padding when the window ends an episode.

Batch format (``EpisodeDataModule`` loaders yield one TensorDict per batch, batch size
(B, T)):

=============================  ======================  =======  =============================
key                            shape                   dtype    meaning
=============================  ======================  =======  =============================
``keys.RGB``                   (B, T, H_img, W_img, 3)  uint8    colour image
``keys.DEPTH``                 (B, T, H_img, W_img)     float32  depth, m (0: no hit)
``keys.SEGMENTATION``          (B, T, H_img, W_img)     int64    ids of :mod:`tactic.keys`
``keys.PROXIMITY``             (B, T, H_img, W_img)     float32  proximity mask in [0, 1]
``keys.TACTILE``               (B, T, 22)               float32  taxel normal forces, N
``keys.Q`` / ``keys.QD``       (B, T, 7)                float32  rad, rad/s
``keys.EE_POS``/``EE_QUAT``    (B, T, 3) / (B, T, 4)    float32  m / (w, x, y, z)
``keys.GOAL_POS/QUAT/Q``       (B, T, 3/4/7)            float32  goal pose and configuration
``keys.ACTION``                (B, T, 7)                float32  executed command, rad/s
``keys.SUCCESS`` ...           (B, T, 1)                bool     success, force_violation,
                                                                 action_clipped
``keys.GOAL_DIST``             (B, T, 1)                float32  m
``keys.UNSENSED_FORCE``        (B, T, 1)                float32  N
``schema.PROGRESS``            (B, T, 5)                float32  progress variables xi_t
``keys.DONE`` / TERMINATED /   (B, T, 1)                bool     set on an episode's last row
TRUNCATED
``schema.EPISODE``             (B, T)                   int64    episode number (index order)
``schema.STEP``                (B, T)                   int64    row index in the episode
=============================  ======================  =======  =============================

The four image keys are absent with ``images=False``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from tensordict import TensorDict
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from tactic import keys
from tactic.data.schema import EPISODE, IMAGE_KEYS, KINDS, PROGRESS_DIM, STEP
from tactic.data.storage import (
    EPISODES_DIR,
    INDEX_FILE,
    TD_DIR,
    DatasetError,
    EpisodeStore,
    check_values,
    load_episode_td,
    read_json,
)

log = logging.getLogger(__name__)


def window_starts(rows: Sequence[int], window: int, stride: int = 1, phase=None) -> np.ndarray:
    """All window starts as an (N, 2) int64 array of (episode, start row).

    Args:
        rows: rows per episode.
        window: rows per window, T = L + H.
        stride: rows between consecutive starts in one episode.
        phase: optional per-episode first start in [0, stride) (random offsets); 0 if None.

    Episodes shorter than ``window`` contribute no window.
    """
    out = []
    for e, n in enumerate(rows):
        p = 0 if phase is None else int(phase[e])
        s = np.arange(p, n - window + 1, stride)
        out.append(np.column_stack([np.full(len(s), e), s]))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 2), np.int64)


class WindowDataset(Dataset):
    """Windows of a dataset's episodes; items are (episode, start) pairs.

    Args:
        root: dataset directory (already validated, e.g. by :class:`EpisodeStore`).
        names: episode directory names; ``episode_ids`` their numbers in the dataset index.
        rows: rows per episode.
        window: T = L + H rows per window.
        images: load the image keys.

    ``dataset[i]`` indexes the stride-1 windows; ``dataset.__getitems__(list)`` returns the
    collated (B, T) TensorDict (the DataLoader uses it with an identity ``collate_fn``).
    Every window served is checked for NaN, inf and ``|x| > 1e6`` in its floating-point
    fields (:func:`~tactic.data.storage.check_values`, on the rows loaded only): a corrupt
    episode raises :class:`DatasetError` naming it and the field instead of training on it.
    """

    def __init__(
        self,
        root: str | Path,
        names: Sequence[str],
        episode_ids: Sequence[int],
        rows: Sequence[int],
        window: int,
        images: bool = True,
    ) -> None:
        self.root = Path(root)
        self.names = list(names)
        self.episode_ids = torch.as_tensor(list(episode_ids), dtype=torch.int64)
        self.rows = np.asarray(rows, dtype=np.int64)
        self.window = window
        self.images = images
        self.index = window_starts(self.rows, window)  # (N, 2) (local episode, start)
        self._tds: list[TensorDict] | None = None

    def __getstate__(self) -> dict:
        # worker processes re-open the memory maps themselves
        return {**self.__dict__, "_tds": None}

    def _episodes(self) -> list[TensorDict]:
        if self._tds is None:
            tds = []
            for n in self.names:
                # checked for non-tensor (pickled) fields first, loaded without unpickling
                td = load_episode_td(self.root / EPISODES_DIR / n / TD_DIR, n)
                if not self.images:
                    td = td.exclude(*IMAGE_KEYS)
                tds.append(td)
            self._tds = tds
        return self._tds

    def __len__(self) -> int:
        return len(self.index)

    def window_at(self, episode: int, start: int) -> TensorDict:
        """The (T,) window of local episode ``episode`` starting at row ``start`` (a copy)."""
        td = self._episodes()[episode][start : start + self.window].clone()
        check_values(td, self.names[episode], first_row=start)
        return self._finish(td, [episode], [start])

    def _finish(self, td: TensorDict, episodes, starts) -> TensorDict:
        """Cast the segmentation and add the episode / step ids to a (..., T) TensorDict."""
        if self.images:
            td.set(keys.SEGMENTATION, td.get(keys.SEGMENTATION).to(torch.int64))
        e = self.episode_ids[torch.as_tensor(episodes)]  # (B,)
        s = torch.as_tensor(starts, dtype=torch.int64)[:, None] + torch.arange(self.window)
        shape = td.batch_size
        td.set(EPISODE, e[:, None].expand(len(e), self.window).reshape(shape).clone())
        td.set(STEP, s.reshape(shape))
        return td

    def __getitem__(self, i: int) -> TensorDict:
        e, s = self.index[i]
        return self.window_at(int(e), int(s))

    def __getitems__(self, idx: list[int]) -> TensorDict:
        """The collated (B, T) batch of windows ``idx``: one copy out of the memory maps."""
        ep, st = self.index[np.asarray(idx, dtype=np.int64)].T
        tds = self._episodes()
        views = [tds[e][s : s + self.window] for e, s in zip(ep.tolist(), st.tolist(), strict=True)]
        batch = torch.stack(views)  # (B, T)
        try:
            check_values(batch, "?")
        except DatasetError:  # name the episode: re-check the windows one by one
            for e, s, v in zip(ep.tolist(), st.tolist(), views, strict=True):
                check_values(v, self.names[e], first_row=s)
            raise
        return self._finish(batch, ep.tolist(), st.tolist())


def shard(indices: np.ndarray, num_replicas: int, rank: int) -> np.ndarray:
    """Rank ``rank``'s share of ``indices`` among ``num_replicas`` processes: every
    ``num_replicas``-th entry from ``rank`` on, after dropping the last ``len % num_replicas``
    entries, so the shares are disjoint and of one length (DDP ranks must run the same
    number of steps).

    Examples:
        >>> shard(np.arange(7), 2, 0).tolist(), shard(np.arange(7), 2, 1).tolist()
        ([0, 2, 4], [1, 3, 5])
    """
    if not 0 <= rank < num_replicas:
        raise ValueError(f"rank {rank} is not in [0, {num_replicas})")
    n = len(indices) - len(indices) % num_replicas
    return indices[:n][rank::num_replicas]


# Both samplers are DistributedSamplers to Lightning: they shard by rank themselves and take
# set_epoch, so a distributed Trainer keeps them instead of wrapping them in another sampler
# (which would pad the epoch with repeated windows). DistributedSampler.__init__ is not
# called: it sizes a fixed dataset, and a strided epoch's size depends on its random phases.
class WindowSampler(DistributedSampler):
    """Training order: windows at ``stride`` with a fresh random phase per episode and epoch.

    With ``stride=1`` every window is used once per epoch, in a random order. The order of
    epoch ``k`` depends only on ``(seed, k)``: training is reproducible. Under DDP each of
    ``num_replicas`` ranks takes its disjoint :func:`shard` of that one order (the tail of
    fewer than ``num_replicas`` windows is left out of that epoch); ``set_epoch`` (called by
    Lightning before every epoch) selects the epoch, and iterating moves to the next one.
    """

    def __init__(
        self,
        rows: Sequence[int],
        window: int,
        stride: int = 1,
        seed: int = 0,
        num_replicas: int = 1,
        rank: int = 0,
    ) -> None:
        if not 0 <= rank < num_replicas:
            raise ValueError(f"rank {rank} is not in [0, {num_replicas})")
        self.rows = np.asarray(rows, dtype=np.int64)
        self.window, self.stride, self.seed = window, stride, seed
        self.num_replicas, self.rank = num_replicas, rank
        self.shuffle, self.drop_last = True, True
        self.epoch = 0
        # flat index of (episode, start) in the stride-1 enumeration of WindowDataset
        counts = np.maximum(self.rows - window + 1, 0)
        self._offset = np.concatenate([[0], np.cumsum(counts)[:-1]])

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _indices(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, epoch])
        phase = rng.integers(0, self.stride, len(self.rows))
        w = window_starts(self.rows, self.window, self.stride, phase)
        flat = self._offset[w[:, 0]] + w[:, 1]
        return shard(flat[rng.permutation(len(flat))], self.num_replicas, self.rank)

    def __len__(self) -> int:
        return len(self._indices(self.epoch))

    def __iter__(self) -> Iterator[int]:
        idx = self._indices(self.epoch)
        self.epoch += 1
        return iter(idx.tolist())


class ShardSampler(DistributedSampler):
    """A fixed order of indices (validation), or this rank's :func:`shard` of it under DDP."""

    def __init__(self, indices: Sequence[int], num_replicas: int = 1, rank: int = 0) -> None:
        self.indices = shard(np.asarray(indices, dtype=np.int64), num_replicas, rank).tolist()
        self.num_replicas, self.rank = num_replicas, rank
        self.shuffle, self.drop_last, self.epoch = False, True, 0

    def __len__(self) -> int:
        return len(self.indices)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)


def _identity(x):
    return x


def split_episodes(
    kinds: Sequence[str], val_fraction: float, seed: int
) -> tuple[list[int], list[int]]:
    """Train / val episode numbers, split per kind (each split gets both kinds when it can).

    At least one episode of each kind with two or more episodes goes to validation when
    ``val_fraction > 0``.
    """
    rng = np.random.default_rng(seed)
    train, val = [], []
    kinds = list(kinds)
    for kind in sorted(set(kinds)):
        ids = np.array([i for i, k in enumerate(kinds) if k == kind])
        ids = ids[rng.permutation(len(ids))]
        n_val = 0
        if val_fraction > 0 and len(ids) >= 2:
            n_val = min(len(ids) - 1, max(1, round(val_fraction * len(ids))))
        val += ids[:n_val].tolist()
        train += ids[n_val:].tolist()
    return sorted(train), sorted(val)


def subset_episodes(
    ids: Sequence[int], kinds: Sequence[str], fraction: float, seed: int
) -> list[int]:
    """A seeded ``fraction`` of the episodes ``ids``, taken per kind (``kinds`` is indexed by
    episode number), at least one of each kind.

    The subsets are nested: for one seed, the episodes of a smaller fraction are among those
    of every larger one, so a data-scaling curve adds data rather than redrawing it.
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"train_fraction must be in (0, 1], got {fraction}")
    if fraction == 1:
        return sorted(ids)
    rng = np.random.default_rng(seed + 1)  # not the split's stream
    out = []
    for kind in sorted({kinds[i] for i in ids}):
        mine = np.array(sorted(i for i in ids if kinds[i] == kind))
        mine = mine[rng.permutation(len(mine))]
        out += mine[: max(1, math.ceil(fraction * len(mine) - 1e-9))].tolist()
    return sorted(out)


class EpisodeDataModule(pl.LightningDataModule):
    """Windows of an offline dataset, split into train / val by episode.

    Opening validates the dataset (a bad episode raises :class:`DatasetError` naming it).
    ``stats``, ``image_size`` and the other properties are available right after
    construction, so LightningCLI can link them into the model (``apply_on="instantiate"``).

    Args:
        root: dataset directory (``tactic collect --out``).
        context: L, context rows of a window.
        horizon: H, prediction rows of a window.
        batch_size: windows per batch.
        val_fraction: fraction of each kind's episodes used for validation.
        train_fraction: train on this seeded fraction of each kind's training episodes
            (:func:`subset_episodes`, nested across fractions); validation is unchanged, so
            models trained on less data are scored on the same episodes.
        kinds: episode kinds to use (default: all).
        images: load RGB-D, segmentation and proximity images.
        stride: rows between training window starts (random phase per epoch).
        val_stride: rows between validation window starts (default: T, non-overlapping).
        num_workers: DataLoader worker processes.
        seed: split and order seed.
        deep_check: verify every file's sha256 when opening (slow).
        worker_start: multiprocessing start method of the loader workers. Workers only read
            memory maps, so ``fork`` is safe and starts in milliseconds; importing torchrl
            makes ``spawn`` the process default, which re-imports torch in every worker
            (seconds each). None: the process default; ignored where fork is unavailable.

    Examples:
        >>> dm = EpisodeDataModule("data/maze_small")  # doctest: +SKIP
        >>> batch = next(iter(dm.train_dataloader()))  # doctest: +SKIP
        >>> batch.batch_size  # doctest: +SKIP
        torch.Size([32, 11])
    """

    def __init__(
        self,
        root: str,
        context: int = 3,  # L
        horizon: int = 8,  # H
        batch_size: int = 32,  # B
        val_fraction: float = 0.1,
        train_fraction: float = 1.0,
        kinds: list[str] | None = None,
        images: bool = True,
        stride: int = 1,
        val_stride: int | None = None,
        num_workers: int = 0,
        seed: int = 0,
        deep_check: bool = False,
        worker_start: str | None = "fork",
    ) -> None:
        super().__init__()
        if kinds is not None and not set(kinds) <= set(KINDS):
            raise ValueError(f"unknown episode kinds {sorted(set(kinds) - set(KINDS))}; "
                             f"known kinds: {list(KINDS)}")  # fmt: skip
        self.root = Path(root)
        self.context, self.horizon = context, horizon
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed
        self.stride = stride
        self.worker_start = worker_start
        self.val_stride = val_stride or context + horizon
        self.store = EpisodeStore(self.root, deep=deep_check,
                                  kinds=tuple(kinds) if kinds else None)  # fmt: skip
        if not len(self.store):
            raise DatasetError(f"dataset {self.root} has no episodes of kinds {kinds or KINDS}")
        self.images = images and bool(self.store.meta.get("images"))
        if images and not self.images:
            log.warning("dataset %s has no images; serving low-dimensional keys only", root)
        # episode numbers are positions in the full index (stable across `kinds` filters)
        all_names = [e["name"] for e in _index(self.root)]
        self.episode_ids = [all_names.index(n) for n in self.store.names]
        kinds_of = [e["kind"] for e in self.store.entries]
        self.train_episodes, self.val_episodes = split_episodes(kinds_of, val_fraction, seed)
        self.train_episodes = subset_episodes(self.train_episodes, kinds_of, train_fraction, seed)
        too_short = [
            n for n, r in zip(self.store.names, self.store.rows, strict=True) if r < self.window
        ]
        if too_short:
            log.warning("%d episodes are shorter than a window (%d rows) and unused: %s",
                        len(too_short), self.window, too_short[:5])  # fmt: skip
        self._stats = self._load_stats()

    # ---------------------------------------------------------------- properties
    @property
    def window(self) -> int:
        """T = L + H rows per window."""
        return self.context + self.horizon

    @property
    def stats(self) -> dict[str, dict[str, torch.Tensor]]:
        """Normalisation statistics: name -> {"mean", "std", "min", "max"} float32 tensors.

        Names: ``action`` (7,) rad/s, ``q`` (7,) rad, ``qd`` (7,) rad/s, ``tactile`` (22,) N,
        ``ee_pos`` (3,) m, ``progress`` (5,).
        """
        return self._stats

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(height, width) px of the images, or None without images."""
        s = self.store.meta.get("image_size")
        return tuple(s) if (s and self.images) else None

    @property
    def n_dof(self) -> int:
        return int(self.store.meta["robot"]["n_dof"])

    @property
    def action_dim(self) -> int:
        return self.n_dof

    @property
    def n_taxels(self) -> int:
        return int(self.store.meta["robot"]["n_taxels"])

    @property
    def progress_dim(self) -> int:
        return PROGRESS_DIM

    @property
    def dt(self) -> float:
        """s, control period (0.025 s = 40 Hz)."""
        return float(self.store.meta["control"]["dt_s"])

    @property
    def k_spr(self) -> float | None:
        """N/m, the spring stiffness fit from the dataset's contacts (None if not fitted)."""
        s = self.store.stats
        return None if not s else float(s["k_spr"]["k_spr"])

    @property
    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-row shape of every served key ("observation/q" -> (7,)), without (B, T)."""
        out = {k: tuple(v["shape"]) for k, v in self.store.meta["row_keys"].items()}
        if not self.images:
            img = {"/".join(k) for k in IMAGE_KEYS}
            out = {k: v for k, v in out.items() if k not in img}
        return {**out, EPISODE: (), STEP: ()}

    def _load_stats(self) -> dict:
        raw = self.store.stats["normalization"] if self.store.stats else None
        if raw is None:
            from tactic.data.stats import normalization_stats

            log.warning(
                "dataset %s has no stats.json; computing statistics in memory "
                "(store them with `tactic data stats %s`)",
                self.root,
                self.root,
            )
            for name, td in zip(self.store.names, self.store.episodes, strict=True):
                check_values(td, name)
            raw = normalization_stats(self.store.episodes)
        return {
            name: {
                f: torch.tensor(v[f], dtype=torch.float32) for f in ("mean", "std", "min", "max")
            }
            for name, v in raw.items()
        }

    # ---------------------------------------------------------------- datasets
    def _dataset(self, episodes: list[int]) -> WindowDataset:
        return WindowDataset(
            self.root,
            [self.store.names[i] for i in episodes],
            [self.episode_ids[i] for i in episodes],
            self.store.rows[episodes] if episodes else [],
            self.window,
            self.images,
        )

    def setup(self, stage: str | None = None) -> None:
        self.train_set = self._dataset(self.train_episodes)
        self.val_set = self._dataset(self.val_episodes)

    def _loader(self, ds: WindowDataset, sampler) -> DataLoader:
        import multiprocessing as mp

        ctx = None
        if self.num_workers > 0 and self.worker_start in mp.get_all_start_methods():
            ctx = mp.get_context(self.worker_start)
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=sampler,
            collate_fn=_identity,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            multiprocessing_context=ctx,
        )

    def replicas(self) -> tuple[int, int]:
        """``(num_replicas, rank)`` of the attached Trainer's processes; ``(1, 0)`` without a
        distributed Trainer (DDP: world size and global rank)."""
        trainer = getattr(self, "trainer", None)
        kw = trainer.distributed_sampler_kwargs if trainer is not None else None
        if not kw:
            return 1, 0
        return int(kw["num_replicas"]), int(kw["rank"])

    def train_dataloader(self) -> DataLoader:
        if not hasattr(self, "train_set"):
            self.setup("fit")
        n, rank = self.replicas()
        sampler = WindowSampler(self.train_set.rows, self.window, self.stride, self.seed,
                                num_replicas=n, rank=rank)  # fmt: skip
        return self._loader(self.train_set, sampler)

    def val_dataloader(self) -> DataLoader:
        if not hasattr(self, "val_set"):
            self.setup("fit")
        ds = self.val_set
        w = window_starts(ds.rows, self.window, self.val_stride)
        counts = np.maximum(ds.rows - self.window + 1, 0)
        offset = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else counts
        flat = (offset[w[:, 0]] + w[:, 1]).tolist() if len(w) else []
        n, rank = self.replicas()
        return self._loader(ds, ShardSampler(flat, n, rank))


def _index(root: Path) -> list[dict]:
    return read_json(root / INDEX_FILE, f"dataset {root}")["episodes"]
