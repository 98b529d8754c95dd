"""Windows at episode boundaries, the sampler, and the DataModule's batch format."""

import numpy as np
import pytest
import torch

from tactic import keys
from tactic.data import EPISODE, STEP, EpisodeDataModule, WindowDataset, WindowSampler
from tactic.data.datamodule import split_episodes, subset_episodes, window_starts
from tactic.data.storage import EpisodeStore
from tactic.testing.data import make_synthetic_dataset


def test_window_starts_respect_episode_boundaries():
    w = window_starts([11, 13, 5, 10, 11], 11)
    assert w.tolist() == [[0, 0], [1, 0], [1, 1], [1, 2], [4, 0]]
    w = window_starts([20], 11, stride=4, phase=[3])
    assert w[:, 1].tolist() == [3, 7]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    rows = (20, 11, 30, 9, 16, 25)
    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "syn", rows=rows, image_size=8)


def test_every_window_is_a_contiguous_slice_of_one_episode(dataset):
    store = EpisodeStore(dataset)
    ds = WindowDataset(dataset, store.names, range(len(store)), store.rows, window=11)
    expected = sum(max(0, r - 11 + 1) for r in store.rows)
    assert len(ds) == expected
    for i in range(len(ds)):
        w = ds[i]
        e = int(w[EPISODE][0])
        s = int(w[STEP][0])
        assert (w[EPISODE] == e).all()
        assert torch.equal(w[STEP], torch.arange(s, s + 11))
        assert s + 11 <= store.rows[e]  # never crosses the episode's end
        ref = store[e][s : s + 11]
        for k in (keys.Q, keys.ACTION, keys.TACTILE, keys.RGB, keys.DONE):
            assert torch.equal(w.get(k), ref.get(k))
        assert w.get(keys.SEGMENTATION).dtype == torch.int64
        # a window that ends an episode ends on its done row with the padded action
        if s + 11 == store.rows[e]:
            assert w.get(keys.DONE)[-1].item() and not w.get(keys.DONE)[:-1].any()
            assert (w.get(keys.ACTION)[-1] == 0).all()


def test_sampler_is_reproducible_and_reshuffles_per_epoch():
    rows = [30, 15, 40]
    a, b = WindowSampler(rows, 11, stride=1, seed=3), WindowSampler(rows, 11, stride=1, seed=3)
    e0a, e0b = list(a), list(b)
    assert e0a == e0b
    assert sorted(e0a) == list(range(sum(r - 10 for r in rows)))  # every window once
    assert list(a) != e0a  # next epoch: another order
    s = WindowSampler(rows, 11, stride=5, seed=0)
    assert len(list(s)) == len(s) <= sum(-(-(r - 10) // 5) for r in rows)


def test_split_is_by_episode_and_keeps_both_kinds():
    kinds = ["expert"] * 10 + ["random"] * 10
    train, val = split_episodes(kinds, 0.2, seed=0)
    assert not set(train) & set(val) and sorted(train + val) == list(range(20))
    assert {kinds[i] for i in val} == {"expert", "random"} and len(val) == 4
    assert split_episodes(kinds, 0.2, seed=0) == (train, val)


def test_training_subsets_are_nested_per_kind_and_keep_validation():
    kinds = ["expert"] * 30 + ["random"] * 30
    train, val = split_episodes(kinds, 0.1, seed=0)
    subsets = {f: subset_episodes(train, kinds, f, seed=0) for f in (0.01, 0.33, 0.66, 1.0)}
    assert subsets[1.0] == train
    for small, large in ((0.01, 0.33), (0.33, 0.66), (0.66, 1.0)):
        assert set(subsets[small]) < set(subsets[large])  # more data adds, never redraws
    for f, ids in subsets.items():
        for kind in ("expert", "random"):
            n_kind = sum(kinds[i] == kind for i in train)
            assert sum(kinds[i] == kind for i in ids) == max(1, int(np.ceil(f * n_kind - 1e-9)))
    assert subset_episodes(train, kinds, 0.33, seed=1) != subsets[0.33]
    with pytest.raises(ValueError, match="train_fraction"):
        subset_episodes(train, kinds, 0.0, seed=0)


def test_datamodule_trains_on_a_fraction_and_validates_on_the_same_episodes(dataset):
    full = EpisodeDataModule(str(dataset), batch_size=2, val_fraction=0.34, seed=1)
    half = EpisodeDataModule(str(dataset), batch_size=2, val_fraction=0.34, seed=1,
                             train_fraction=0.5)  # fmt: skip
    assert half.val_episodes == full.val_episodes
    assert set(half.train_episodes) < set(full.train_episodes)
    train_eps = set(np.asarray(half.episode_ids)[half.train_episodes].tolist())
    for b in half.train_dataloader():
        assert set(b[EPISODE][:, 0].tolist()) <= train_eps


def test_datamodule_batch_format(dataset):
    dm = EpisodeDataModule(str(dataset), batch_size=4, val_fraction=0.34, seed=1)
    assert not set(dm.train_episodes) & set(dm.val_episodes)
    assert dm.window == 11 and dm.image_size == (8, 8) and dm.action_dim == 7
    assert dm.stats["action"]["mean"].shape == (7,) and dm.stats["tactile"]["std"].shape == (22,)
    assert dm.shapes["observation/rgb"] == (8, 8, 3)
    batch = next(iter(dm.train_dataloader()))
    assert batch.batch_size == torch.Size([4, 11])
    assert (
        batch.get(keys.RGB).shape == (4, 11, 8, 8, 3) and batch.get(keys.RGB).dtype == torch.uint8
    )
    assert batch.get(keys.SEGMENTATION).dtype == torch.int64
    assert batch.get(keys.ACTION).shape == (4, 11, 7)
    assert batch.get(keys.SUCCESS).shape == (4, 11, 1)
    assert batch.get(EPISODE).shape == (4, 11)
    train_eps = set(np.asarray(dm.episode_ids)[dm.train_episodes].tolist())
    for b in dm.train_dataloader():
        assert set(b[EPISODE][:, 0].tolist()) <= train_eps
    for b in dm.val_dataloader():
        assert not set(b[EPISODE][:, 0].tolist()) & train_eps


def test_datamodule_is_reproducible_with_workers_and_without_images(dataset):
    a = EpisodeDataModule(str(dataset), batch_size=3, seed=5, images=False)
    b = EpisodeDataModule(str(dataset), batch_size=3, seed=5, images=False, num_workers=2)
    assert keys.RGB not in next(iter(a.train_dataloader())).keys(True)
    for x, y in zip(a.train_dataloader(), b.train_dataloader(), strict=True):
        assert torch.equal(x[EPISODE], y[EPISODE]) and torch.equal(x[STEP], y[STEP])
        assert torch.equal(x.get(keys.Q), y.get(keys.Q))


def test_unknown_kind_lists_known(dataset):
    with pytest.raises(ValueError, match="expert"):
        EpisodeDataModule(str(dataset), kinds=["teleop"])


@pytest.mark.parametrize("name", ["maze_small.yaml", "maze_paper.yaml"])
def test_data_configs_instantiate(name, dataset):
    """Every config in configs/data builds its DataModule (on a synthetic dataset)."""
    import importlib
    from pathlib import Path

    import yaml

    cfg = yaml.safe_load((Path(__file__).parents[2] / "configs" / "data" / name).read_text())
    spec = cfg["data"]
    module, cls = spec["class_path"].rsplit(".", 1)
    dm = getattr(importlib.import_module(module), cls)(**{**spec["init_args"], "root": dataset})
    assert dm.window == 11 and dm.batch_size == 32
