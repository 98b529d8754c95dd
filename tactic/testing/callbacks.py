"""Callbacks for tests of training runs.

:class:`BatchRecorder` writes the windows every process trained on, so a test of a DDP fit
(separate processes, launched by Lightning) can check that the ranks' shards are disjoint.
"""

from __future__ import annotations

import json
from pathlib import Path

import lightning.pytorch as pl

from tactic.data.schema import EPISODE, STEP


class BatchRecorder(pl.Callback):
    """Record ``(epoch, episode, start row)`` of every training window this process drew.

    At the end of the fit, rank ``r`` writes ``out_dir/rank<r>.json``:
    ``{"rank", "world_size", "windows": [[epoch, episode, start], ...]}``.

    Args:
        out_dir: folder of the per-rank files (created).
    """

    def __init__(self, out_dir: str) -> None:
        super().__init__()
        self.out_dir = Path(out_dir)
        self.windows: list[list[int]] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx: int) -> None:
        episodes = batch.get(EPISODE)[:, 0].tolist()  # (B,) episode of each window
        starts = batch.get(STEP)[:, 0].tolist()  # (B,) its first row
        self.windows += [
            [trainer.current_epoch, e, s] for e, s in zip(episodes, starts, strict=True)
        ]

    def on_fit_end(self, trainer, pl_module) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        out = {"rank": trainer.global_rank, "world_size": trainer.world_size,
               "windows": self.windows}  # fmt: skip
        (self.out_dir / f"rank{trainer.global_rank}.json").write_text(json.dumps(out))
