"""Data collection on Tabletop Reach: the RRT on its blocks, every driver, the ci preset."""

import numpy as np
import pytest
import torch

from tactic import keys
from tactic.data.collect import Collector, collect
from tactic.data.drivers import DRIVERS
from tactic.data.presets import preset
from tactic.data.rrt import MODES, CollisionChecker, RRTConfig, plan
from tactic.data.storage import EpisodeStore
from tactic.envs import make


@pytest.fixture(scope="module")
def env():
    e = make("reach", seed=0, images=False)
    yield e
    e.close()


def test_rrt_treats_the_rigid_blocks_as_obstacles_in_both_modes(env):
    env.set_seed(0)
    env.reset()
    lay = env.layout
    scene = env.planning_scene()
    assert len(scene.compliant_geoms) == 0  # no block may be pushed into
    np.testing.assert_array_equal(scene.mocap_pos[env.ix.obstacle_mocap], lay["obstacle_pos"])
    # the straight joint-space line hits a block; find a configuration on it that does
    qs = [(1 - s) * lay["q_start"] + s * lay["q_goal"] for s in np.linspace(0, 1, 60)]
    hits = []
    for q in qs:
        env.set_arm(q)
        hits.append(any(p > 0 for _, p in env.robot_obstacle_contacts()))
    assert any(hits)
    q_hit = qs[hits.index(True)]
    for mode in MODES:
        checker = CollisionChecker(env, RRTConfig(mode=mode))
        assert checker.valid(lay["q_start"]) and checker.valid(lay["q_goal"])
        assert not checker.valid(q_hit), mode
    res = plan(env, RRTConfig(), seed=0)
    assert res.success and res.path.shape[1] == 7
    np.testing.assert_array_equal(res.path[0], lay["q_start"])
    # the planned path is clear of the blocks at the checker's resolution
    checker = CollisionChecker(env, RRTConfig())
    for a, b in zip(res.path[:-1], res.path[1:], strict=True):
        assert checker.segment_valid(a, b)


# the drivers that follow an RRT path (Granular's pushers need particles, not a path)
PATH_DRIVERS = sorted(n for n in DRIVERS.names() if DRIVERS.entry(n).meta.get("path", True))


@pytest.mark.parametrize("name", PATH_DRIVERS)
def test_every_registered_driver_commands_the_panda(env, name):
    """track, random and tactic-k (with the controller the caller builds) on Reach."""
    from tactic.cli.collect import build_controller

    cfg = preset("ci", task="reach", images=False, expert=name if name != "random" else "track")
    col = Collector(cfg, controller=lambda e: build_controller("tactic-k", e))
    try:
        driver = col.drivers["random" if name == "random" else "expert"]
        col.sim.set_seed(1)
        td = col.sim.reset()
        res = plan(col.sim, cfg.planner, seed=1)
        assert res.success
        driver.reset(col.sim, res.path, np.random.default_rng(0))
        for _ in range(3):
            u = driver(td)
            assert u.shape == (7,) and torch.isfinite(u).all()
            assert (u.abs() <= col.sim.robot.qd_max.float() + 1e-6).all()
            td = col.sim.step(td.set(keys.ACTION, u))["next"]
    finally:
        col.close()


@pytest.mark.slow
def test_the_ci_preset_collects_reach_and_validates(tmp_path):
    cfg = preset("ci", task="reach")
    report = collect(tmp_path / "reach_ci", cfg, workers=1, progress=False)
    assert report["collected"] == cfg.n_expert + cfg.n_random and not report["failed"]
    store = EpisodeStore(tmp_path / "reach_ci", deep=True)  # validates every array
    assert store.meta["task"] == "reach" and store.meta["robot"]["name"] == "panda"
    assert store.meta["robot"]["n_taxels"] == 291
    for i, entry in enumerate(store.entries):
        td = store[i]
        assert td.get(keys.TACTILE).shape[1:] == (291,)
        assert td.get(keys.RGB).shape[1:] == (cfg.image_size, cfg.image_size, 3)
        if entry["kind"] == "expert":
            assert entry["success"] and td.get(keys.SUCCESS)[-1].item()
    assert store.meta["collection"]["task"] == "reach"
