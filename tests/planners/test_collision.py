"""Tests of the learned self-collision term (tactic.planners.collision) and of its MuJoCo
labels and training (tactic.models.self_collision) against MuJoCo's own distance queries."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from tactic.checkpoints import resolve_checkpoint
from tactic.models.self_collision import (
    collision_model,
    pair_distances,
    sample_configurations,
    save_self_collision,
    self_collision_labels,
    support_signed_distance,
)
from tactic.planners.collision import (
    CHECKPOINT_VERSION,
    SelfCollisionConfig,
    SelfCollisionNet,
    load_self_collision,
    self_collision_cost,
)

SHIPPED_FILE = resolve_checkpoint(None, "self_collision_kinova3", required=False)

# elbow folded to 2.6 rad (limit 2.66) and wrist 2 to 2.2 rad (limit 2.23): the bracelet is
# pressed into the first half-arm; checked by rendering and with mj_collision (5.7 cm overlap)
FOLDED = np.array([0.0, 0.0, 0.0, 2.6, 0.0, 2.2, 0.0])

shipped = pytest.mark.skipif(SHIPPED_FILE is None, reason="no shipped self-collision checkpoint")


@pytest.fixture(scope="module")
def net():
    return load_self_collision()


def test_checked_pairs(robot):
    names = set(collision_model(robot).pair_names)
    assert len(names) == 21  # 8 collision hulls, 28 pairs, 7 adjacent ones skipped
    assert ("base_collision", "s_collision") not in names  # base vs shoulder: adjacent
    assert ("ha2_collision", "f_collision") not in names  # parent-child
    assert ("base_collision", "b_collision") in names  # the fixed base is checked
    assert ("ha1_collision", "b_collision") in names


def test_labels_straight_arm_free_folded_arm_collides(robot):
    d = self_collision_labels(robot, np.stack([np.zeros(7), FOLDED]))
    assert d.shape == (2,)
    assert d[0] > 0.05  # arm straight up: > 5 cm clearance everywhere
    assert d[1] < -0.05  # bracelet inside the half-arm hull
    np.testing.assert_allclose(
        self_collision_labels(robot, FOLDED[None], margin=0.01), d[1:] - 0.01
    )


def test_labels_are_the_pairwise_minimum(robot):
    """The label pass skips fallbacks that cannot be the minimum; the result must not change."""
    cm = collision_model(robot)
    rng = np.random.default_rng(7)
    q = np.clip(FOLDED + 0.4 * rng.standard_normal((60, 7)), cm.q_low, cm.q_high)
    pairs = pair_distances(robot, q)
    assert pairs.shape == (60, 21)
    np.testing.assert_array_equal(self_collision_labels(robot, q), pairs.min(axis=1))


def test_folded_collision_matches_mj_collision(robot):
    """Independent check: MuJoCo's collision pipeline reports the same penetration."""
    cm = collision_model(robot)
    data = mujoco.MjData(cm.model)
    data.qpos[cm.qpos_adr] = FOLDED
    mujoco.mj_forward(cm.model, data)
    ha1, b = cm.model.geom("ha1_collision").id, cm.model.geom("b_collision").id
    depth = [c.dist for c in data.contact[: data.ncon] if {c.geom1, c.geom2} == {ha1, b}]
    k = cm.pair_names.index(("ha1_collision", "b_collision"))
    assert pair_distances(robot, FOLDED[None])[0, k] == pytest.approx(min(depth), abs=1e-4)


def test_support_distance_matches_mj_geom_distance(robot):
    """The fallback formula agrees with mj_geomDistance where MuJoCo is not degenerate."""
    cm = collision_model(robot)
    data = mujoco.MjData(cm.model)
    q = sample_configurations(cm, 40, np.random.default_rng(3))
    q[0] = FOLDED
    checked = 0
    for qi in q:
        data.qpos[cm.qpos_adr] = qi
        mujoco.mj_kinematics(cm.model, data)
        for a, b in cm.pairs.tolist():
            ref = mujoco.mj_geomDistance(cm.model, data, a, b, 0.05, None)
            if ref == 0.0 or ref >= 0.05:
                continue
            va = data.geom_xpos[a] + cm.hulls[a] @ data.geom_xmat[a].reshape(3, 3).T
            vb = data.geom_xpos[b] + cm.hulls[b] @ data.geom_xmat[b].reshape(3, 3).T
            assert support_signed_distance(va, vb) == pytest.approx(ref, abs=2e-4)
            checked += 1
    assert checked >= 5


def test_net_shapes_and_dtypes():
    net = SelfCollisionNet(SelfCollisionConfig(hidden=16, layers=2))
    for dtype in (torch.float32, torch.float64):
        q = torch.zeros(5, 4, 7, dtype=dtype)
        d, c = net(q), self_collision_cost(net, q)
        assert d.shape == c.shape == (5, 4) and d.dtype == c.dtype == dtype
        assert (c >= 0).all()
    with pytest.raises(ValueError, match="7 joints"):
        net(torch.zeros(3, 6))


def test_save_load_round_trip_and_checks(tmp_path):
    net = SelfCollisionNet(SelfCollisionConfig(hidden=16, layers=2)).eval()
    path = tmp_path / "sc.pt"
    names = tuple(f"j{i}" for i in range(7))
    save_self_collision(net, path, "kinova3", names, {"n_samples": 0}, {})
    loaded = load_self_collision(path)
    q = torch.randn(10, 7)
    torch.testing.assert_close(loaded(q), net(q))
    assert loaded.checkpoint_info["version"] == CHECKPOINT_VERSION

    with pytest.raises(ValueError, match="robot"):
        load_self_collision(path, robot="panda")
    ckpt = torch.load(path, weights_only=True)
    ckpt["version"] = CHECKPOINT_VERSION + 1
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match="version"):
        load_self_collision(path)
    with pytest.raises(FileNotFoundError, match="train_self_collision.py"):
        load_self_collision(tmp_path / "missing.pt")
    with pytest.raises(IsADirectoryError, match="directory"):
        load_self_collision(tmp_path)
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_self_collision(tmp_path / "empty.pt")
    with pytest.raises(FileNotFoundError, match="'ur5'"):
        load_self_collision(robot="ur5")  # nothing shipped for it


def test_shipped_weights_found_through_the_environment_variable(tmp_path, monkeypatch):
    net = SelfCollisionNet(SelfCollisionConfig(hidden=8, layers=1)).eval()
    names = tuple(f"j{i}" for i in range(7))
    save_self_collision(net, tmp_path / "self_collision_kinova3.pt", "kinova3", names, {}, {})
    monkeypatch.setenv("TACTIC_CHECKPOINTS", str(tmp_path))
    assert load_self_collision().config.hidden == 8


@shipped
def test_shipped_checkpoint_contents(net):
    info = net.checkpoint_info
    assert info["robot"] == "kinova3" and info["version"] == CHECKPOINT_VERSION
    assert info["features"]["type"] == "sincos"
    assert info["data"]["n_samples"] > 0 and "val" in info["metrics"]
    assert SHIPPED_FILE.stat().st_size < 1_000_000


@shipped
def test_shipped_checkpoint_agrees_with_mujoco(robot, net):
    cm = collision_model(robot)
    rng = np.random.default_rng(2024)  # fresh configurations, not the training seed
    q = sample_configurations(cm, 300, rng)
    # and 200 near the folded collision, where both answers occur
    near = np.clip(FOLDED + 0.5 * rng.standard_normal((200, 7)), cm.q_low, cm.q_high)
    q = np.concatenate([q, near])
    truth = self_collision_labels(robot, q) < 0
    with torch.no_grad():
        pred = net(torch.as_tensor(q)).numpy() < 0
    assert (pred[:300] == truth[:300]).mean() >= 0.9
    assert 0.2 < truth[300:].mean() < 0.8
    assert (pred[300:] == truth[300:]).mean() >= 0.9


@shipped
def test_shipped_cost_batched(net):
    q = torch.zeros(64, 10, 7, dtype=torch.float64)
    q[:, 5] = torch.as_tensor(FOLDED)
    cost = self_collision_cost(net, q)
    assert cost.shape == (64, 10) and cost.dtype == torch.float64
    assert (cost[:, 0] == 0).all() and (cost[:, 5] > 0.03).all()
    torch.testing.assert_close(self_collision_cost(net, q.float()), cost.float())
