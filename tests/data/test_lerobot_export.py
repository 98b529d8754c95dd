"""LeRobot v3.0 export: files readable with pyarrow / av, values equal to ours, round trip."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from tactic import keys
from tactic.data.schema import PROGRESS
from tactic.data.storage import EpisodeStore, key_str
from tactic.testing.data import make_synthetic_dataset

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("av")

from tactic.data.lerobot import (  # noqa: E402
    SEG_SCALE,
    VECTORS,
    VIDEOS,
    decode_video,
    export_lerobot,
    import_lerobot,
    read_frames,
)

ROWS = (9, 6, 11)  # written expert, random, expert
STORED = (9, 11, 6)  # in index order (kind, then index): expert_00000, expert_00001, random_00000


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("lerobot")
    src = make_synthetic_dataset(root / "src", rows=ROWS, image_size=16)
    # two episodes per file: the third starts file-001, so offsets restart there
    res = export_lerobot(src, root / "out", episodes_per_file=2, crf=0)
    return EpisodeStore(src), res.root, res


def _cat(store, ks):
    return np.concatenate(
        [np.concatenate([np.asarray(td.get(k)).reshape(len(td), -1) for k in ks], 1)
         for td in store.episodes]
    )  # fmt: skip


def test_layout_and_info(exported):
    store, out, res = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 40 and info["total_episodes"] == 3 and info["total_frames"] == sum(ROWS)
    assert info["splits"] == {"train": "0:3"} and info["total_tasks"] == 2
    for ci, fi in ((0, 0), (0, 1)):
        assert (out / info["data_path"].format(chunk_index=ci, file_index=fi)).is_file()
        for name in VIDEOS:
            path = info["video_path"].format(video_key=name, chunk_index=ci, file_index=fi)
            assert (out / path).is_file()
    f = info["features"]
    n, ns = store.meta["robot"]["n_dof"], store.meta["robot"]["n_taxels"]
    assert f["observation.state"]["shape"] == [2 * n]
    assert f["observation.tactile"]["shape"] == [ns]
    assert f["observation.tactile"]["names"][:2] == ["taxel_000", "taxel_001"]
    assert f["action"]["shape"] == [n] and f["action"]["dtype"] == "float32"
    assert f["observation.images.rgb"]["dtype"] == "video"
    assert f["observation.images.rgb"]["shape"] == [16, 16, 3]
    assert f["observation.images.depth"]["shape"] == [16, 16, 1]
    for name, ft in f.items():
        assert len(ft["shape"]) >= 1, name
        if ft["names"] is not None and ft["dtype"] != "video":
            assert len(ft["names"]) == ft["shape"][0], name


def test_frames_match_our_rows(exported):
    store, out, _ = exported
    frames = read_frames(out)
    T = sum(STORED)
    assert len(frames["index"]) == T
    np.testing.assert_array_equal(frames["index"], np.arange(T))
    ep = np.repeat(np.arange(3), STORED)
    np.testing.assert_array_equal(frames["episode_index"], ep)
    fi = np.concatenate([np.arange(r) for r in STORED])
    np.testing.assert_array_equal(frames["frame_index"], fi)
    np.testing.assert_allclose(frames["timestamp"], fi / 40.0, rtol=0, atol=1e-6)
    for name, (ks, dtype) in VECTORS.items():
        np.testing.assert_array_equal(frames[name], _cat(store, ks).astype(dtype), err_msg=name)
    # the state is [q, qd] and the last frame of each episode is done with a zero action
    n = store.meta["robot"]["n_dof"]
    np.testing.assert_array_equal(frames["observation.state"][:, :n], _cat(store, [keys.Q]))
    last = np.cumsum(STORED) - 1
    assert frames["next.done"][:, 0].nonzero()[0].tolist() == last.tolist()
    assert not frames["action"][last].any()
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pylist()
    kinds = [e["kind"] for e in store.entries]
    texts = {t["task_index"]: t["task"] for t in tasks}
    for e, kind in enumerate(kinds):
        assert texts[int(frames["task_index"][ep == e][0])].endswith(
            "expert demonstration" if kind == "expert" else "random play"
        )


def test_episodes_metadata(exported):
    store, out, _ = exported
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["length"] for e in eps] == list(STORED)
    assert [e["dataset_from_index"] for e in eps] == [0, 9, 20]
    assert [e["dataset_to_index"] for e in eps] == [9, 20, 26]
    assert [e["data/file_index"] for e in eps] == [0, 0, 1]
    name = "observation.images.rgb"
    assert [e[f"videos/{name}/from_timestamp"] for e in eps] == [0.0, 9 / 40, 0.0]
    assert [e[f"videos/{name}/to_timestamp"] for e in eps] == [9 / 40, 20 / 40, 6 / 40]
    assert [e["tactic.name"] for e in eps] == store.names
    q = _cat(store, [keys.Q, keys.QD])[:9]
    np.testing.assert_allclose(eps[0]["stats/observation.state/mean"], q.mean(0), rtol=1e-6)


def test_videos_decode_to_our_images(exported):
    store, out, _ = exported
    depth_max = json.loads((out / "meta/info.json").read_text())["features"][
        "observation.images.depth"]["info"]["tactic.depth_max_m"]  # fmt: skip
    for name, key in VIDEOS.items():
        rgb = key == keys.RGB
        a = decode_video(out / f"videos/{name}/chunk-000/file-000.mp4", rgb)
        b = decode_video(out / f"videos/{name}/chunk-000/file-001.mp4", rgb)
        assert len(a) == STORED[0] + STORED[1] and len(b) == STORED[2], name
        assert a.shape[1:3] == (16, 16)
        ours = np.concatenate([np.asarray(td.get(key)) for td in store.episodes])
        got = np.concatenate([a, b])
        if rgb:  # crf 0: 4:4:4 at QP 0, only the colour-space rounding remains
            assert np.abs(got.astype(int) - ours).max() <= 3
        elif key == keys.SEGMENTATION:
            np.testing.assert_array_equal(got, ours.astype(np.uint8) * SEG_SCALE)
        elif key == keys.DEPTH:
            assert np.abs(got / 255.0 * depth_max - ours).max() <= depth_max / 510 + 1e-6
        else:
            assert np.abs(got / 255.0 - ours).max() <= 1 / 510 + 1e-6


def test_stats_match_numpy(exported):
    store, out, _ = exported
    stats = json.loads((out / "meta/stats.json").read_text())
    for name, (ks, _) in VECTORS.items():
        x = _cat(store, ks).astype(np.float64)
        st = stats[name]
        np.testing.assert_allclose(st["mean"], x.mean(0), rtol=1e-9, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(st["std"], x.std(0), rtol=1e-6, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(st["min"], x.min(0), err_msg=name)
        np.testing.assert_allclose(st["max"], x.max(0), err_msg=name)
        np.testing.assert_allclose(st["q50"], np.quantile(x, 0.5, axis=0), err_msg=name)
        assert st["count"] == [sum(STORED)]
    rgb = np.concatenate([np.asarray(td.get(keys.RGB)) for td in store.episodes]) / 255.0
    st = stats["observation.images.rgb"]
    assert np.asarray(st["mean"]).shape == (3, 1, 1)  # per channel, in [0, 1], as LeRobot's
    np.testing.assert_allclose(np.asarray(st["mean"])[:, 0, 0], rgb.mean((0, 1, 2)), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(st["std"])[:, 0, 0], rgb.std((0, 1, 2)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(st["max"])[:, 0, 0], rgb.max((0, 1, 2)))


def test_round_trip(exported, tmp_path):
    store, out, _ = exported
    back = EpisodeStore(import_lerobot(out, tmp_path / "back"))
    assert back.names == store.names
    assert back.meta["row_keys"] == store.meta["row_keys"]
    depth_max = json.loads((out / "meta/info.json").read_text())["features"][
        "observation.images.depth"]["info"]["tactic.depth_max_m"]  # fmt: skip
    tol = {keys.RGB: 3, keys.DEPTH: depth_max / 510 + 1e-6, keys.PROXIMITY: 1 / 510 + 1e-6}
    for a, b in zip(store.episodes, back.episodes, strict=True):
        for k in a.keys(include_nested=True, leaves_only=True):
            x, y = a.get(k), b.get(k)
            assert x.shape == y.shape and x.dtype == y.dtype, key_str(k)
            if k in tol:
                assert (x.double() - y.double()).abs().max() <= tol[k], key_str(k)
            else:  # vectors, flags, progress and segmentation: bit for bit
                assert (x == y).all(), key_str(k)
    assert PROGRESS in back[0].keys(include_nested=True)


def test_refuses_foreign_or_existing(exported, tmp_path):
    from tactic.data.storage import DatasetError

    store, out, _ = exported
    with pytest.raises(FileExistsError):
        export_lerobot(store.root, out)
    with pytest.raises(DatasetError, match="info.json is missing"):
        import_lerobot(tmp_path, tmp_path / "x")


def test_cli_export_import(tmp_path):
    from tactic.cli.data import main

    src = make_synthetic_dataset(tmp_path / "src", rows=(5, 4), image_size=None)
    assert main(["export", "--format", "lerobot", str(tmp_path / "lr"), str(src)]) == 0
    info = json.loads((tmp_path / "lr/meta/info.json").read_text())
    assert info["video_path"] is None and info["total_frames"] == 9
    assert main(["import", "--format", "lerobot", str(tmp_path / "lr"), str(tmp_path / "b")]) == 0
    assert EpisodeStore(tmp_path / "b").names == EpisodeStore(src).names


def _rerun_importable() -> bool:
    if importlib.util.find_spec("rerun") is None:
        return False
    try:
        import rerun  # noqa: F401  (fails when its pyarrow does not fit the installed numpy)
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _rerun_importable(), reason="rerun-sdk not importable")
def test_rerun_lerobot_reader_reads_the_export(exported):
    """An independent reader of the layout (rerun's LeRobot loader) finds every episode."""
    from rerun.experimental import LeRobotReader

    _, out, _ = exported
    reader = LeRobotReader(out)
    assert reader.version == "v3" and reader.episodes() == [0, 1, 2]
    for e, rows in enumerate(STORED):
        counts: dict[str, int] = {}
        for chunk in reader.stream(e).collect().stream():
            if "frame_index" in chunk.timeline_names:
                counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
        assert counts["/observation.tactile"] == rows
        assert counts["/action"] == rows
        assert counts["/observation.images.rgb"] >= rows  # samples (+ codec config rows)
