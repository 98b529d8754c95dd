"""Offline datasets: collection, memory-mapped episode storage, and the Lightning DataModule.

- :mod:`tactic.data.rrt`: RRT-Connect in joint space with bounded contact (the data
  collection's path planner, not a controller: those are in :mod:`tactic.planners`).
- :mod:`tactic.data.drivers`: the driver registry: expert drivers and random play.
- :mod:`tactic.data.presets`: ``CollectConfig`` and the registered size presets.
- :mod:`tactic.data.collect`: resumable collection (``tactic collect``), the ``Collector``.
- :mod:`tactic.data.workers`: the worker pool, signal handling, no orphaned workers.
- :mod:`tactic.data.metadata`: a dataset's ``metadata.json``.
- :mod:`tactic.data.storage`: on-disk layout, atomic episodes, validation (no unpickling,
  no non-finite values), the dataset lock.
- :mod:`tactic.data.stats`: normalisation statistics, ``k_spr`` fit, summary.
- :mod:`tactic.data.datamodule`: windows of L + H rows for training.
- :mod:`tactic.data.schema`: dataset-only keys (progress variables, episode / step ids).
"""

from tactic.data.datamodule import EpisodeDataModule, WindowDataset, WindowSampler
from tactic.data.schema import EPISODE, PROGRESS, STEP
from tactic.data.storage import DatasetError, EpisodeStore

__all__ = [
    "EPISODE",
    "PROGRESS",
    "STEP",
    "DatasetError",
    "EpisodeDataModule",
    "EpisodeStore",
    "WindowDataset",
    "WindowSampler",
]
