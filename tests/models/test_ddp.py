"""DDP training: the DataModule's shards, and a real 2-process CPU DDP fit (gloo).

The fit runs in a subprocess (`python -m tactic fit ... --trainer.strategy=ddp`): Lightning
launches the second rank by re-running that command, and one process can hold only one DDP
fit (a second one would find the rendezvous port taken).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tactic.data.datamodule import EpisodeDataModule, ShardSampler, WindowSampler, shard

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
ROWS = (40, 35, 30, 38, 33, 36)  # 3 expert + 3 random episodes


def test_shards_are_disjoint_equal_and_cover_the_epoch():
    rows = [30, 15, 40, 22]
    whole = WindowSampler(rows, 11, stride=3, seed=4)
    ranks = [WindowSampler(rows, 11, stride=3, seed=4, num_replicas=3, rank=r) for r in range(3)]
    for epoch in range(3):
        for s in (whole, *ranks):
            s.set_epoch(epoch)
        order = list(whole)
        parts = [list(s) for s in ranks]
        assert len({len(p) for p in parts}) == 1  # equal: DDP ranks step together
        flat = sum(parts, [])
        assert len(set(flat)) == len(flat)  # disjoint
        n = len(order) - len(order) % 3
        assert sorted(flat) == sorted(order[:n])  # the one epoch order, minus its tail
        for r, p in enumerate(parts):
            assert p == order[:n][r::3]
    whole.set_epoch(0)
    assert list(whole) != order  # another epoch, another order
    val = [ShardSampler(range(9), 2, r) for r in range(2)]
    assert [list(v) for v in val] == [[0, 2, 4, 6], [1, 3, 5, 7]]
    with pytest.raises(ValueError, match="rank 2 is not in"):
        shard(np.arange(4), 2, 2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from tactic.testing.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "maze", rows=ROWS)


def _expected_order(root, epoch: int) -> list[tuple[int, int]]:
    """(episode, start) of the single-process training order of ``epoch``."""
    dm = EpisodeDataModule(str(root), batch_size=2, stride=4, seed=0)
    dm.setup("fit")
    ds = dm.train_set
    s = WindowSampler(ds.rows, dm.window, dm.stride, dm.seed)
    s.set_epoch(epoch)
    return [(int(ds.episode_ids[ds.index[i][0]]), int(ds.index[i][1])) for i in s]


@pytest.mark.slow
def test_two_process_cpu_ddp_fit(dataset, tmp_path):
    rec = tmp_path / "drawn"
    argv = [
        sys.executable, "-m", "tactic", "fit", "--config",
        str(CONFIGS / "maze/world_model_cpu.yaml"), "--data.init_args.root", str(dataset),
        "--data.init_args.batch_size", "2", "--trainer.max_epochs", "2",
        "--trainer.strategy", "ddp", "--trainer.devices", "2", "--trainer.accelerator", "cpu",
        "--trainer.limit_val_batches", "1", "--trainer.enable_progress_bar", "false",
        "--trainer.enable_model_summary", "false",
        "--trainer.callbacks+=tactic.testing.callbacks.BatchRecorder",
        f"--trainer.callbacks.out_dir={rec}",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path.cwd())}
    proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    drawn = [json.loads((rec / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [d["world_size"] for d in drawn] == [2, 2]
    for epoch in (0, 1):
        order = _expected_order(dataset, epoch)
        parts = [[tuple(w[1:]) for w in d["windows"] if w[0] == epoch] for d in drawn]
        assert len(parts[0]) == len(parts[1]) > 0
        assert not set(parts[0]) & set(parts[1])  # disjoint shards
        n = len(order) - len(order) % 2
        for r in (0, 1):  # each rank: its shard of the epoch's one order, in that order
            assert parts[r] == order[:n][r::2]
    assert _expected_order(dataset, 0) != _expected_order(dataset, 1)  # reshuffled by epoch

    from tactic import keys
    from tactic.models import WorldModel
    from tactic.testing.models import synthetic_batch

    (last,) = tmp_path.glob("runs/world_model_cpu/version_*/checkpoints/last.ckpt")
    model = WorldModel.load(last)
    b = synthetic_batch(2, 11, 16)
    with torch.no_grad():
        z = model.encode(b)
        assert model.rollout(z[:, :3], b[keys.ACTION][:, 2:10]).shape == (2, 8, z.shape[-1])
    assert torch.load(last, weights_only=True)["epoch"] == 1
