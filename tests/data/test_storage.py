"""Episode storage: round trip, atomic writes, incomplete and corrupted episode detection."""

import json
import shutil

import pytest
import torch

from tactic import keys
from tactic.data.storage import (
    EPISODE_FILE,
    EPISODES_DIR,
    INDEX_FILE,
    TD_DIR,
    DatasetError,
    EpisodeStore,
    check_episode,
    remove_incomplete,
    scan_episodes,
    write_episode,
)
from tactic.data.testing import make_synthetic_dataset, synthetic_episode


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


def test_temporary_and_incomplete_directories_are_ignored_and_removed(tmp_path):
    td = synthetic_episode(5, image_size=None)
    write_episode(tmp_path, "expert_00000", td, {"kind": "expert", "index": 0})
    eps = tmp_path / EPISODES_DIR
    (eps / ".tmp-expert_00001-123-abc" / TD_DIR).mkdir(parents=True)  # crash while writing
    (eps / "expert_00002").mkdir()  # a directory without episode.json
    assert set(scan_episodes(tmp_path)) == {"expert_00000"}
    gone = remove_incomplete(tmp_path)
    assert sorted(gone) == [".tmp-expert_00001-123-abc", "expert_00002"]
    assert sorted(p.name for p in eps.iterdir()) == ["expert_00000"]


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
