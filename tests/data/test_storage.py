"""Episode storage: round trip, atomic writes, incomplete and corrupted episode detection,
no code run from data, non-finite values, foreign directories, the dataset lock."""

import json
import multiprocessing as mp
import os
import pickle
import shutil
import time

import numpy as np
import pytest
import torch

from tactic import keys
from tactic.data.storage import (
    EPISODE_FILE,
    EPISODES_DIR,
    INDEX_FILE,
    LOCK_FILE,
    QUARANTINE_DIR,
    TD_DIR,
    DatasetError,
    DatasetLock,
    EpisodeStore,
    check_episode,
    hold_writer_lock,
    quarantine,
    remove_temporary,
    scan_dataset,
    scan_episodes,
    sha256_file,
    write_episode,
)
from tactic.testing.data import make_synthetic_dataset, synthetic_episode


def test_round_trip_is_lossless(tmp_path):
    td = synthetic_episode(13, image_size=8, seed=3)
    write_episode(tmp_path, "expert_00000", td, {"kind": "expert", "index": 0})
    info, back = check_episode(tmp_path, "expert_00000", deep=True)
    assert info["rows"] == 13 and info["kind"] == "expert"
    assert set(back.keys(True, True)) == set(td.keys(True, True))
    for k in td.keys(True, True):
        assert back.get(k).dtype == td.get(k).dtype, k
        assert torch.equal(back.get(k), td.get(k)), k
    assert back.get(keys.RGB).dtype == torch.uint8


def test_existing_episode_is_never_overwritten(tmp_path):
    td = synthetic_episode(5, image_size=None)
    write_episode(tmp_path, "random_00000", td, {"kind": "random", "index": 0})
    with pytest.raises(DatasetError, match="random_00000"):
        write_episode(tmp_path, "random_00000", td, {"kind": "random", "index": 0})


def test_only_the_writers_temporary_directories_are_removed(tmp_path):
    td = synthetic_episode(5, image_size=None)
    write_episode(tmp_path, "expert_00000", td, {"kind": "expert", "index": 0})
    eps = tmp_path / EPISODES_DIR
    (eps / ".tmp-expert_00001-123-0123abcd" / TD_DIR).mkdir(parents=True)  # crash while writing
    (eps / "expert_00002").mkdir()  # a directory without episode.json: broken, not deleted
    (eps / "notes").mkdir()  # a user's folder
    (eps / ".tmp-my-scratch").mkdir()  # not the writer's: its name has no pid and hex tag
    shutil.copytree(eps / "expert_00000", eps / "expert_00000 copy")  # a user's backup copy
    shutil.copytree(eps / "expert_00000", eps / "expert_00003")  # a copy in another slot
    scan = scan_dataset(tmp_path)
    assert set(scan.episodes) == {"expert_00000"} == set(scan_episodes(tmp_path))
    assert scan.temporary == [".tmp-expert_00001-123-0123abcd"]
    assert sorted(scan.broken) == ["expert_00002", "expert_00003"]
    assert sorted(scan.foreign) == [".tmp-my-scratch", "expert_00000 copy", "notes"]
    gone = remove_temporary(tmp_path)
    assert gone == [".tmp-expert_00001-123-0123abcd"]
    left = [".tmp-my-scratch", "expert_00000", "expert_00000 copy", "expert_00002",
            "expert_00003", "notes"]  # fmt: skip
    assert sorted(p.name for p in eps.iterdir()) == left


def test_quarantine_moves_a_broken_episode_aside(tmp_path):
    write_episode(tmp_path, "random_00004", synthetic_episode(5, image_size=None),
                  {"kind": "random", "index": 4})  # fmt: skip
    (tmp_path / EPISODES_DIR / "random_00004" / EPISODE_FILE).write_text("{trunc")
    dst = quarantine(tmp_path, "random_00004", "episode random_00004: bad json")
    assert dst.parent == tmp_path / QUARANTINE_DIR and dst.name.startswith("random_00004-")
    assert (dst / EPISODE_FILE).read_text() == "{trunc"  # kept for inspection
    assert not (tmp_path / EPISODES_DIR / "random_00004").exists()
    assert scan_dataset(tmp_path).episodes == {}


@pytest.fixture()
def dataset(tmp_path):
    return make_synthetic_dataset(tmp_path / "ds", rows=(12, 14, 11), image_size=8, stats=False)


def _largest_file(root, name):
    files = [p for p in (root / EPISODES_DIR / name / TD_DIR).rglob("*.memmap")]
    return max(files, key=lambda p: p.stat().st_size)


def test_store_opens_a_valid_dataset(dataset):
    store = EpisodeStore(dataset, deep=True)
    assert store.names == ["expert_00000", "expert_00001", "random_00000"]
    assert store.rows.tolist() == [12, 11, 14]


def test_truncated_file_is_detected_naming_the_episode(dataset):
    f = _largest_file(dataset, "expert_00001")
    f.write_bytes(f.read_bytes()[:-7])
    with pytest.raises(DatasetError, match=r"episode expert_00001: file .*truncated"):
        EpisodeStore(dataset)


def test_flipped_bytes_are_detected_by_the_deep_check(dataset):
    f = _largest_file(dataset, "random_00000")
    b = bytearray(f.read_bytes())
    b[0] ^= 0xFF
    f.write_bytes(bytes(b))
    EpisodeStore(dataset)  # same size: the fast check passes
    with pytest.raises(DatasetError, match="episode random_00000: .* sha256"):
        EpisodeStore(dataset, deep=True)


def test_missing_episode_and_missing_json_are_named(dataset):
    shutil.rmtree(dataset / EPISODES_DIR / "expert_00000")
    with pytest.raises(DatasetError, match="episode expert_00000: directory .* missing"):
        EpisodeStore(dataset)


def test_unreadable_episode_json_is_named(dataset):
    (dataset / EPISODES_DIR / "random_00000" / EPISODE_FILE).write_text("{not json")
    with pytest.raises(DatasetError, match="episode random_00000: .* not valid JSON"):
        EpisodeStore(dataset)


def test_inconsistent_rows_are_named(dataset):
    index = json.loads((dataset / INDEX_FILE).read_text())
    index["episodes"][1]["rows"] += 1
    (dataset / INDEX_FILE).write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="episode expert_00001: index says"):
        EpisodeStore(dataset)


def test_shape_that_disagrees_with_metadata_is_named(tmp_path):
    root = make_synthetic_dataset(tmp_path / "ds", rows=(12,), image_size=8, stats=False)
    meta = json.loads((root / "metadata.json").read_text())
    meta["row_keys"]["observation/q"]["shape"] = [6]
    (root / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="episode expert_00000: observation/q"):
        EpisodeStore(root)


def test_missing_dataset_gives_a_clear_error(tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        EpisodeStore(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="metadata.json is missing"):
        EpisodeStore(tmp_path / "empty")


# ------------------------------------------------------------------ no code runs from data
class _RunsCode:
    """Unpickling this creates ``path`` (stands for any code a pickle can run)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _plant_pickled_field(root, name, marker):
    """Add a pickled non-tensor field ``observation/note`` to a stored episode, as a
    tensordict save of ``td.set_non_tensor(("observation", "note"), obj)`` writes it."""
    obs = root / EPISODES_DIR / name / TD_DIR / "observation"
    meta = json.loads((obs / "meta.json").read_text())
    meta["note"] = {"type": "NonTensorData"}
    (obs / "meta.json").write_text(json.dumps(meta))
    (obs / "note").mkdir()
    (obs / "note" / "meta.json").write_text(json.dumps(
        {"_type": "<class 'tensordict.tensorclass.NonTensorData'>", "_metadata": None,
         "_is_non_tensor": True}))  # fmt: skip
    (obs / "note" / "other.pickle").write_bytes(pickle.dumps({"data": _RunsCode(marker)}))
    # a hostile dataset is self-consistent: its episode.json lists the files, sizes, sha256
    ep = root / EPISODES_DIR / name
    info = json.loads((ep / EPISODE_FILE).read_text())
    info["files"] = {
        str(p.relative_to(ep / TD_DIR)): {"bytes": p.stat().st_size, "sha256": sha256_file(p)}
        for p in sorted((ep / TD_DIR).rglob("*")) if p.is_file()
    }  # fmt: skip
    (ep / EPISODE_FILE).write_text(json.dumps(info))


def test_the_planted_pickle_would_run_code():
    """The payload is real: tensordict's loader, allowed to unpickle, runs it."""
    import tempfile

    from tensordict import TensorDict

    with tempfile.TemporaryDirectory() as d:
        root = make_synthetic_dataset(os.path.join(d, "ds"), rows=(6,), image_size=None,
                                      stats=False)  # fmt: skip
        marker = root / "ran"
        _plant_pickled_field(root, "expert_00000", marker)
        try:
            TensorDict.load_memmap(root / EPISODES_DIR / "expert_00000" / TD_DIR,
                                   allow_pickle=True)  # fmt: skip
        except Exception:  # the payload returns a file object, not a field value
            pass
        assert marker.exists()


def test_a_dataset_never_unpickles(tmp_path, caplog):
    from tactic.cli import data as cli_data
    from tactic.data import EpisodeDataModule, WindowDataset

    root = make_synthetic_dataset(tmp_path / "ds", rows=(12, 14, 11), image_size=8)
    marker = tmp_path / "ran"
    _plant_pickled_field(root, "random_00000", marker)
    msg = r"episode random_00000: .*observation/note"
    with pytest.raises(DatasetError, match=msg):
        EpisodeStore(root)
    with pytest.raises(DatasetError, match=msg):
        EpisodeStore(root, deep=True)
    with pytest.raises(DatasetError, match=msg):
        EpisodeDataModule(str(root), context=2, horizon=3, batch_size=2)
    ds = WindowDataset(root, ["random_00000"], [0], [14], window=5, images=False)
    with pytest.raises(DatasetError, match=msg):
        ds[0]  # the loader (and its worker processes) refuse too
    for args in (["info", str(root)], ["info", str(root), "--verify"], ["stats", str(root)]):
        caplog.clear()
        assert cli_data.main(args) == 1
        assert "observation/note" in caplog.text and "random_00000" in caplog.text
    assert not marker.exists()


def test_non_tensor_files_and_classes_are_refused(dataset):
    td_dir = dataset / EPISODES_DIR / "expert_00000" / TD_DIR
    (td_dir / "goal" / "other.pickle").write_bytes(b"not even a pickle")
    with pytest.raises(DatasetError, match=r"episode expert_00000: .*goal/other.pickle"):
        EpisodeStore(dataset)
    (td_dir / "goal" / "other.pickle").unlink()
    meta = json.loads((td_dir / "meta.json").read_text())
    meta["_type"] = "<class 'somepackage.Evil'>"
    (td_dir / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"episode expert_00000: .*somepackage.Evil"):
        EpisodeStore(dataset)


# ------------------------------------------------------------------ non-finite values
@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e30])
def test_same_size_corruption_is_an_error_at_stats_and_load_time(tmp_path, value, caplog):
    from tactic.cli import data as cli_data
    from tactic.data import EpisodeDataModule
    from tactic.data.stats import write_stats

    root = make_synthetic_dataset(tmp_path / "ds", rows=(12, 14, 11), image_size=8)
    f = root / EPISODES_DIR / "expert_00001" / TD_DIR / "observation" / "q.memmap"
    n = f.stat().st_size // 4
    np.full(n, value, dtype=np.float32).tofile(f)  # same size: the fast checks pass
    EpisodeStore(root)
    msg = r"episode expert_00001: field observation/q holds"
    with pytest.raises(DatasetError, match=msg):
        write_stats(root)
    assert cli_data.main(["stats", str(root)]) == 1 and "observation/q" in caplog.text
    dm = EpisodeDataModule(str(root), context=2, horizon=3, batch_size=64, val_fraction=0.0)
    with pytest.raises(DatasetError, match=msg):
        next(iter(dm.train_dataloader()))
    shutil.rmtree(root / EPISODES_DIR / "expert_00001")  # the others still load
    index = json.loads((root / INDEX_FILE).read_text())
    index["episodes"] = [e for e in index["episodes"] if e["name"] != "expert_00001"]
    (root / INDEX_FILE).write_text(json.dumps(index))
    batch = next(iter(EpisodeDataModule(str(root), context=2, horizon=3).train_dataloader()))
    assert torch.isfinite(batch.get(keys.Q)).all()


def test_the_deep_check_finds_non_finite_values(tmp_path):
    td = synthetic_episode(6, image_size=4)
    td.get(keys.DEPTH)[3, 1, 2] = float("nan")
    write_episode(tmp_path, "expert_00000", td, {"kind": "expert", "index": 0})
    check_episode(tmp_path, "expert_00000")  # sizes and sha256 are right: only values show it
    with pytest.raises(DatasetError, match=r"expert_00000: field observation/depth .* row 3"):
        check_episode(tmp_path, "expert_00000", deep=True)


# ------------------------------------------------------------------ the dataset lock
def test_the_lock_is_exclusive_even_within_one_process(tmp_path):
    with DatasetLock(tmp_path):
        with pytest.raises(DatasetError, match=rf"process {os.getpid()} .*{LOCK_FILE}"):
            DatasetLock(tmp_path).__enter__()
    assert not (tmp_path / LOCK_FILE).exists()
    with DatasetLock(tmp_path):  # released: taken again
        pass


def test_a_left_over_lock_file_is_taken(tmp_path):
    (tmp_path / LOCK_FILE).write_text("999999999")  # e.g. left by kill -9 of its holder
    with DatasetLock(tmp_path):
        assert (tmp_path / LOCK_FILE).read_text() == str(os.getpid())


def _contend(root, barrier, won):
    barrier.wait()
    try:
        with DatasetLock(root):
            won.put(os.getpid())
            time.sleep(1.0)
    except DatasetError:
        pass


def test_concurrent_collections_get_the_lock_once(tmp_path):
    ctx = mp.get_context("fork")
    barrier, won = ctx.Barrier(4), ctx.Queue()
    procs = [ctx.Process(target=_contend, args=(tmp_path, barrier, won)) for _ in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(30)
    winners = []
    while not won.empty():
        winners.append(won.get())
    assert len(winners) == 1


def _writer(root, ready, stop):
    hold_writer_lock(root)
    ready.set()
    stop.wait(30)


def test_a_live_writer_of_an_earlier_run_blocks_the_lock(tmp_path):
    ctx = mp.get_context("fork")
    ready, stop = ctx.Event(), ctx.Event()
    p = ctx.Process(target=_writer, args=(tmp_path, ready, stop))
    p.start()
    assert ready.wait(30)
    with pytest.raises(DatasetError, match=rf"\[{p.pid}\]\) are still writing"):
        DatasetLock(tmp_path, wait_s=0.3).__enter__()
    stop.set()
    p.join(30)
    with DatasetLock(tmp_path, wait_s=5.0):
        pass
