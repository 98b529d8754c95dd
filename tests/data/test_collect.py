"""End-to-end collection on the real Maze env, metadata, alignment, crash and resume."""

import dataclasses
import hashlib
import json
import os
import shutil

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.data.collect import collect, preset
from tactic.data.drivers import TrackConfig
from tactic.data.schema import PROGRESS
from tactic.data.storage import EPISODES_DIR, INDEX_FILE, TD_DIR, DatasetError, EpisodeStore

# one fast expert episode (ends at success, ~2 s) and one random-play episode of 0.5 s, 32 x 32
# (rendering dominates the cost: ~40 ms a frame on one core at any small size)
CFG = preset("ci", n_expert=1, n_random=1, random_seconds=0.5, expert_seconds=8.0, image_size=32,
             track=TrackConfig(kp=6.0, speed=(1.2, 1.2)))  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("collect") / "maze_tiny"
    report = collect(root, CFG, workers=1, progress=False)
    return root, report


def _hashes(root, names):
    out = {}
    for n in names:
        for p in sorted((root / EPISODES_DIR / n).rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_tiny_collection_end_to_end(tiny):
    from tactic.robots.assets import DATA_DIR

    root, report = tiny
    assert report["collected"] == 2 and not report["failed"]
    assert report["acceptance"]["expert"] > 0
    store = EpisodeStore(root, deep=True)
    assert store.names == ["expert_00000", "random_00000"]
    meta = store.meta
    layout = (DATA_DIR / "kinova3_taxels.json").read_bytes()
    assert meta["taxel_layout"]["sha256"] == hashlib.sha256(layout).hexdigest()
    assert np.asarray(meta["camera"]["K"]).shape == (3, 3)
    assert np.asarray(meta["camera"]["T_base_cam"]).shape == (4, 4)
    assert meta["control"]["rate_hz"] == pytest.approx(40.0)
    assert meta["image_size"] == [32, 32] and meta["collection"]["seed"] == 0
    assert {"torch", "mujoco", "tensordict"} <= set(meta["versions"])
    stats = store.stats
    assert set(stats["normalization"]) >= {"action", "q", "qd", "tactile"}
    assert "k_spr" in stats["k_spr"] and "rms" in stats["k_spr"]

    expert, rand = store[0], store[1]
    assert store.entries[0]["success"] and expert.get(keys.TERMINATED)[-1].item()
    assert expert.get(keys.SUCCESS)[-1].item() and not expert.get(keys.DONE)[:-1].any()
    assert rand.batch_size[0] == 21 and rand.get(keys.TRUNCATED)[-1].item()  # 0.5 s at 40 Hz
    assert (
        expert.get(keys.RGB).shape[1:] == (32, 32, 3) and expert.get(keys.RGB).dtype == torch.uint8
    )
    assert expert.get(keys.SEGMENTATION).max() <= keys.OBJECT
    # progress variables agree with the environment's own goal distance
    np.testing.assert_allclose(
        expert.get(PROGRESS)[:, 0], expert.get(keys.GOAL_DIST)[:, 0], atol=1e-5
    )


def test_action_at_row_t_is_the_command_applied_after_observation_t(tiny):
    """Replaying the stored commands in a fresh env reproduces every stored observation."""
    from tactic.envs import make

    root, _ = tiny
    store = EpisodeStore(root)
    td, info = store[0], store.entries[0]
    env = make("maze", seed=0, images=False)
    env.set_seed(info["seed"])
    obs = env.reset()
    q = [obs.get(keys.Q)]
    for a in td.get(keys.ACTION)[:-1]:
        obs.set(keys.ACTION, a.clone())
        obs = env.step(obs)["next"]
        q.append(obs.get(keys.Q))
    env.close()
    assert torch.equal(torch.stack(q), td.get(keys.Q).clone())
    assert (td.get(keys.ACTION)[-1] == 0).all()  # the final row's command was never executed


def test_changed_configuration_is_refused(tiny, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(tiny[0], root)
    with pytest.raises(DatasetError, match="another configuration"):
        collect(root, dataclasses.replace(CFG, image_size=48), workers=1, progress=False)


def test_interrupted_collection_keeps_earlier_episodes_and_resumes(tiny, tmp_path, monkeypatch):
    root = tmp_path / "ds"
    shutil.copytree(tiny[0], root)
    before = _hashes(root, ["expert_00000", "random_00000"])
    real_rename = os.rename

    def crash(src, dst):  # the process dies while committing random_00001
        if os.path.basename(dst) == "random_00001":
            raise KeyboardInterrupt("simulated crash")
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", crash)
    with pytest.raises(KeyboardInterrupt):
        collect(root, dataclasses.replace(CFG, n_random=2), workers=1, progress=False)
    monkeypatch.undo()
    (tmp,) = (root / EPISODES_DIR).glob(".tmp-random_00001-*")
    crashed = TensorDict.load_memmap(tmp / TD_DIR).clone()
    index = json.loads((root / INDEX_FILE).read_text())
    assert [e["name"] for e in index["episodes"]] == ["expert_00000", "random_00000"]
    assert len(EpisodeStore(root, deep=True)) == 2  # the earlier episodes are intact
    assert _hashes(root, ["expert_00000", "random_00000"]) == before

    report = collect(root, dataclasses.replace(CFG, n_random=2), workers=1, progress=False)
    assert report["collected"] == 1 and report["skipped"] == 2
    assert [p.startswith(".tmp-random_00001-") for p in report["removed"]] == [True]
    store = EpisodeStore(root, deep=True)
    assert store.names == ["expert_00000", "random_00000", "random_00001"]
    assert not list((root / EPISODES_DIR).glob(".tmp-*"))
    assert _hashes(root, ["expert_00000", "random_00000"]) == before  # skipped, not redone
    # the redone episode is the same as the one lost in the crash (deterministic seeds)
    assert (store[2] == crashed).all()


def test_cli_collect_and_info(tmp_path, capsys):
    from tactic.cli import collect as cli_collect
    from tactic.cli import data as cli_data

    out = tmp_path / "cli"
    args = ["--preset", "ci", "--expert", "0", "--random", "1", "--random-seconds", "0.25",
            "--image-size", "32", "--no-progress", "--out", str(out)]  # fmt: skip
    assert cli_collect.main(args) == 0
    assert cli_collect.main(args) == 0  # resumed: nothing left to do
    assert len(EpisodeStore(out)) == 1
    capsys.readouterr()
    assert cli_data.main(["info", str(out), "--verify", "--plot", str(tmp_path / "p.png")]) == 0
    text = capsys.readouterr().out
    assert "random" in text and "k_spr" in text and "force histogram" in text
    assert (tmp_path / "p.png").stat().st_size > 0
    assert cli_data.main(["info", str(tmp_path / "missing")]) == 1
