"""End-to-end collection on the real Maze env, metadata, alignment, crash and resume,
broken and foreign episode directories, drivers from the registry, signals and orphans."""

import dataclasses
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.data.collect import collect
from tactic.data.drivers import TrackConfig
from tactic.data.presets import preset
from tactic.data.schema import PROGRESS
from tactic.data.storage import (
    EPISODE_FILE,
    EPISODES_DIR,
    INDEX_FILE,
    QUARANTINE_DIR,
    STATS_FILE,
    TD_DIR,
    DatasetError,
    EpisodeStore,
)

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
    # the default Maze carries the simulated skin; the file recorded is that layout's
    assert meta["robot"]["skin"] == meta["taxel_layout"]["name"] == "sim"
    layout = (DATA_DIR / "kinova3_sim_taxels.json").read_bytes()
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


def test_a_corrupt_episode_json_is_quarantined_and_collected_again(tiny, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(tiny[0], root)
    before = _hashes(root, ["random_00000"])
    (root / EPISODES_DIR / "random_00000" / EPISODE_FILE).write_text('{"kind": "ran')  # torn
    report = collect(root, CFG, workers=1, progress=False)
    assert report["collected"] == 1 and report["quarantined"] == ["random_00000"]
    (moved,) = (root / QUARANTINE_DIR).iterdir()
    assert moved.name.startswith("random_00000-") and (moved / TD_DIR).is_dir()
    store = EpisodeStore(root, deep=True)
    assert store.names == ["expert_00000", "random_00000"]

    def data(h):  # episode.json records the planner's wall-clock time; the data are exact
        return {k: v for k, v in h.items() if not k.endswith(EPISODE_FILE)}

    assert data(_hashes(root, ["random_00000"])) == data(before)  # collected again, the same
    stats = json.loads((root / STATS_FILE).read_text())
    assert stats["episodes"] == 2 and stats["rows"] == int(store.rows.sum())


def test_foreign_directories_are_neither_indexed_nor_deleted(tiny, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(tiny[0], root)
    eps = root / EPISODES_DIR
    shutil.copytree(eps / "expert_00000", eps / "expert_00000.bak")  # a user's backup copy
    (eps / "notes").mkdir()
    (eps / "notes" / "todo.txt").write_text("look at expert_00000")
    report = collect(root, CFG, workers=1, progress=False)
    assert report["collected"] == 0 and report["skipped"] == 2 and report["removed"] == []
    index = json.loads((root / INDEX_FILE).read_text())
    assert [e["name"] for e in index["episodes"]] == ["expert_00000", "random_00000"]
    assert EpisodeStore(root).names == ["expert_00000", "random_00000"]
    assert (eps / "notes" / "todo.txt").read_text() == "look at expert_00000"
    assert (eps / "expert_00000.bak" / EPISODE_FILE).is_file()


def test_an_episode_of_another_dataset_in_a_slot_is_not_adopted(tiny, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(tiny[0], root)
    eps = root / EPISODES_DIR
    info = json.loads((eps / "random_00000" / EPISODE_FILE).read_text())
    info["seed"] += 1  # as if it came from another collection
    (eps / "random_00000" / EPISODE_FILE).write_text(json.dumps(info))
    report = collect(root, CFG, workers=1, progress=False)
    assert report["quarantined"] == ["random_00000"] and report["collected"] == 1
    assert EpisodeStore(root).entries[1]["seed"] == info["seed"] - 1


def test_a_driver_registered_outside_the_package_collects(tmp_path):
    """A new expert driver is a class plus one registration; the collector finds it."""
    from tactic.data.drivers import DRIVERS, PathTracker

    @DRIVERS.register("slow-track", kind="expert", config="track")
    class SlowTracker(PathTracker):
        def velocity(self, q, speed=None):
            return super().velocity(q, speed) * 0.9

    try:
        cfg = dataclasses.replace(CFG, expert="slow-track", n_random=0, images=False)
        report = collect(tmp_path / "ds", cfg, workers=1, progress=False, kinds=("expert",))
        assert report["collected"] == 1
        assert EpisodeStore(tmp_path / "ds").entries[0]["driver"] == "slow-track"
    finally:
        DRIVERS.unregister("slow-track")


def test_the_controller_driven_expert_gets_its_controller_from_the_caller(tmp_path):
    """The tactic-k driver drives with the controller the caller passes in (data/ never
    imports the planners); without one, the error says how to pass it."""
    from tactic.cli.collect import build_controller
    from tactic.data.collect import Collector
    from tactic.data.drivers import ControllerExpert

    cfg = dataclasses.replace(CFG, expert="tactic-k", images=False)
    with pytest.raises(ValueError, match="controller=factory"):
        Collector(cfg)
    made = []

    def factory(env):
        made.append(env)
        return build_controller("tactic-k", env)

    col = Collector(cfg, controller=factory)
    try:
        assert isinstance(col.drivers["expert"], ControllerExpert) and made == [col.sim]
        td = col.sim.reset()
        col.drivers["expert"].reset(col.sim, None, np.random.default_rng(0))
        u = col.drivers["expert"](td)
        assert u.shape == (7,) and torch.isfinite(u).all()
    finally:
        col.close()


# ------------------------------------------------------------------ signals and orphans
def _children(pid):
    """Pids of the live descendants of ``pid`` (from /proc)."""
    parent = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait(cond, timeout, step=0.2):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return cond()


def test_workers_die_with_their_parent():
    """kill -9 of a process whose child called die_with_parent takes the child with it."""
    code = (
        "import multiprocessing as mp, os, time\n"
        "from tactic.data.workers import die_with_parent\n"
        "def child(parent):\n"
        "    die_with_parent(parent)\n"
        "    time.sleep(120)\n"
        "if __name__ == '__main__':\n"
        "    p = mp.get_context('fork').Process(target=child, args=(os.getpid(),))\n"
        "    p.start()\n"
        "    print(p.pid, flush=True)\n"
        "    time.sleep(120)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(proc.stdout.readline())
    time.sleep(0.5)  # let the child set its death signal
    assert _alive(child)
    proc.kill()
    proc.wait(10)
    assert _wait(lambda: not _alive(child), 10)


def _complete(out):
    """Names of the complete episode directories (temporary ones excluded)."""
    eps = out / EPISODES_DIR
    return sorted(d.name for d in eps.iterdir() if not d.name.startswith(".tmp-"))


def _start_collect(out, *extra):
    args = [
        sys.executable,
        "-m",
        "tactic",
        "collect",
        "--preset",
        "ci",
        "--expert",
        "3",
        "--random",
        "3",
        "--workers",
        "2",
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip

    def busy():  # both workers started and the first episode being written
        eps = out / EPISODES_DIR
        return len(_children(proc.pid)) >= 2 and eps.is_dir() and any(eps.iterdir())

    assert _wait(busy, 300), "collection did not start"
    return proc, _children(proc.pid)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_parent_stops_every_worker(tmp_path, sig):
    out = tmp_path / "ds"
    proc, kids = _start_collect(out)
    proc.send_signal(sig)
    assert proc.wait(60) == 128 + sig
    written = _complete(out)
    assert "rerun the same command to resume" in proc.stderr.read()
    assert _wait(lambda: not any(_alive(k) for k in kids), 5), "orphaned workers"
    time.sleep(3)
    assert _complete(out) == written  # nothing was written after the parent stopped
    # what finished is indexed and intact (an episode renamed into place just before the
    # signal, whose result the parent never got, is adopted by the next run)
    assert set(EpisodeStore(out, deep=True).names) <= set(written)


@pytest.mark.slow
def test_a_rerun_right_after_kill_9_of_the_parent_completes(tmp_path):
    out = tmp_path / "ds"
    proc, kids = _start_collect(out)
    proc.kill()
    proc.wait(30)
    written = _complete(out)
    assert _wait(lambda: not any(_alive(k) for k in kids), 5), "orphaned workers"
    assert _complete(out) == written  # the workers died with their parent, mid-episode
    # immediately: orphans must neither keep writing nor make the rerun fail
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    rerun = subprocess.run(
        [sys.executable, "-m", "tactic", "collect", "--preset", "ci", "--expert", "3",
         "--random", "3", "--workers", "2", "--no-progress", "--out", str(out)],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert "already exists" not in rerun.stderr
    assert not any(_alive(k) for k in kids)
    store = EpisodeStore(out, deep=True)
    assert len(store) == 6 and not list((out / EPISODES_DIR).glob(".tmp-*"))
