"""Offline datasets: collection, memory-mapped episode storage, and the Lightning DataModule.

- :mod:`tactic.data.planner`: RRT-Connect in joint space with bounded contact.
- :mod:`tactic.data.drivers`: expert drivers and random play.
- :mod:`tactic.data.collect`: resumable, parallel collection (``tactic collect``).
- :mod:`tactic.data.storage`: on-disk layout, atomic episodes, validation.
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
