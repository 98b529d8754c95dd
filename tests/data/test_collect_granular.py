"""Data collection on Granular: the pushing drivers, the task's presets, the ci preset."""

import math

import mujoco
import numpy as np
import pytest
import torch

from tactic import keys
from tactic.data import EpisodeDataModule
from tactic.data.collect import collect
from tactic.data.drivers import DRIVERS
from tactic.data.presets import PRESETS, preset
from tactic.data.push import PushConfig, PushToPile, ee_velocity_command, push_yaw
from tactic.data.storage import EpisodeStore
from tactic.envs import make


@pytest.fixture(scope="module")
def env():
    e = make("granular", seed=0, images=False)
    yield e
    e.close()


def test_presets_of_the_task():
    for name in PRESETS.names():
        cfg = preset(name, task="granular")
        assert (cfg.task, cfg.expert, cfg.random) == ("granular", "push", "random-push")
    paper = preset("paper", task="granular", seed=3)
    assert (paper.n_expert, paper.n_random, paper.expert_seconds, paper.seed) == (200, 800, 30.0, 3)
    assert preset("ci", task="granular").n_expert == 1
    # other tasks keep the registered presets, and their fingerprints (resumed datasets) do
    # not change with the fields Granular added
    maze = preset("ci", task="maze")
    assert (maze.expert, maze.random, maze.n_expert) == ("track", "random", 2)
    assert "push" not in maze.fingerprint() and "random" not in maze.fingerprint()
    granular = preset("ci", task="granular")
    assert granular.fingerprint()["random"] == "random-push"
    granular.push.push_speed = (0.1, 0.1)  # a changed driver setting is part of it
    assert granular.fingerprint()["push"]["push_speed"] == (0.1, 0.1)
    for name in ("push", "random-push"):
        assert DRIVERS.entry(name).meta["path"] is False


def test_push_yaw_points_the_paddle_face_along_the_push():
    for a in np.linspace(-math.pi, math.pi, 13):
        d = np.array([math.cos(a), math.sin(a)])
        yaw = push_yaw(d)
        assert -math.pi / 2 <= yaw < math.pi / 2
        normal = np.array([math.sin(yaw), -math.cos(yaw)])  # the hand's y axis at that yaw
        assert abs(abs(normal @ d) - 1) < 1e-12


def test_ee_velocity_command_against_mujocos_jacobian(env):
    """J u equals the asked end-effector twist (J from MuJoCo, not from the robot model)."""
    env.set_seed(0)
    env.reset()
    q = env.layout["q_goal"]
    env.set_arm(q)
    jp, jr = np.zeros((3, env.model.nv)), np.zeros((3, env.model.nv))
    mujoco.mj_jacBody(env.model, env.data, jp, jr, env.ix.ee_body)
    J = np.vstack([jp, jr])[:, env.ix.robot_dof]
    v, w = np.array([0.05, -0.02, 0.01]), np.array([0.0, 0.1, -0.2])
    u = ee_velocity_command(env.robot, q, v, w, damping=1e-4, q_rest=env.robot.q_home,
                            k_null=0.5)  # fmt: skip
    np.testing.assert_allclose(J @ u, np.concatenate([v, w]), atol=1e-5)


def test_the_scripted_pusher_lowers_the_paddle_and_pushes(env):
    env.set_seed(1)
    td = env.reset()
    drv = PushToPile(PushConfig(), dt=env.cfg.control_dt)
    drv.reset(env, None, np.random.default_rng(0))
    p0 = td.get(keys.PARTICLES).clone()
    lowest = np.inf
    for _ in range(100):
        td = env.step(td.set(keys.ACTION, drv(td)))["next"]
        p, R = env.ee_pose()
        lowest = min(lowest, (p + R[:, 2] * 0.09)[2])  # the paddle's bottom edge, m
    assert drv.pushes >= 1
    assert lowest < env.cfg.push_height + 0.01  # it came down to the table to push
    moved = (td.get(keys.PARTICLES) - p0)[:, :2].norm(dim=-1)
    assert (moved > 0.01).sum() >= 3  # and particles went along


@pytest.mark.slow
def test_ci_preset_collects(tmp_path):
    cfg = preset("ci", task="granular")
    report = collect(tmp_path / "ds", cfg, workers=1, progress=False)
    assert report["collected"] == 2 and not report["failed"]
    store = EpisodeStore(tmp_path / "ds")
    assert len(store) == 2
    for i in range(2):
        ep = store[i]
        rows = ep.batch_size[0]
        assert rows == round(cfg.expert_seconds / 0.025) + 1
        assert ep.get(keys.PARTICLES).shape == (rows, 200, 3)
        assert ep.get(keys.GOAL_PARTICLES).shape == (rows, 200, 3)
        assert ep.get(keys.RGB).shape == (rows, 32, 32, 3)
        assert torch.isfinite(ep.get(keys.GOAL_DIST)).all()
    infos = sorted(store.entries, key=lambda e: e["kind"])
    assert [e["driver"] for e in infos] == ["push", "random-push"]
    assert all(e["plan"] is None for e in infos)
    # training windows carry the particles along (for Chamfer scores of predictions)
    dm = EpisodeDataModule(str(tmp_path / "ds"), batch_size=2, val_fraction=0.5)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch.get(keys.PARTICLES).shape == (2, 11, 200, 3)
