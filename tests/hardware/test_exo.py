"""Exoskeleton: pairing, every safety check, and a teleoperated demonstration recorded from a
simulated exoskeleton driving the MuJoCo arm into a dataset."""

import numpy as np
import pytest

from tactic import keys
from tactic.hardware.exo import (
    ExoReading,
    SafetyConfig,
    SimulatedExoskeleton,
    Teleoperator,
    TeleopSafety,
    episode_from_rows,
    pair,
    ticks_to_rad,
    write_teleop_episode,
)
from tactic.hardware.robot import MujocoRobot

SIGNS = np.array([1, -1, 1, -1, 1, 1, -1], dtype=float)
THETA0 = np.array([0.3, -1.2, 2.0, 0.1, -0.4, 0.9, 1.5])


def _reading(theta, trigger=True):
    return ExoReading(np.asarray(theta, float), trigger, 0.6 if trigger else 0.0, 0.0)


def test_ticks_to_rad():
    np.testing.assert_allclose(
        ticks_to_rad([2048, 3072, 1024, 0]), [0.0, np.pi / 2, -np.pi / 2, -np.pi]
    )


def test_pairing_recovers_the_offsets_and_signs():
    rng = np.random.default_rng(0)
    q0 = np.array([0.0, -0.35, 3.14, -2.27, 0.0, -0.52, 1.57])
    al = pair([_reading(THETA0 + rng.normal(0, 1e-3, 7)) for _ in range(20)], q0, SIGNS)
    np.testing.assert_allclose(al.theta0, THETA0, atol=1e-3)
    dq = np.array([0.1, -0.2, 0.05, 0.3, 0.0, -0.1, 0.2])
    np.testing.assert_allclose(al.target(THETA0 + SIGNS * dq), q0 + dq, atol=1e-3)
    moving = [_reading(THETA0 + [0, 0, 0, 0.01 * i, 0, 0, 0]) for i in range(10)]
    with pytest.raises(ValueError, match="joint 3 moved"):
        pair(moving, q0, SIGNS)
    with pytest.raises(ValueError, match="signs"):
        pair([_reading(THETA0)] * 3, q0, np.ones(7) * 2)


def _safety(**kw):
    return TeleopSafety(-np.ones(7) * 2, np.ones(7) * 2, np.ones(7), SafetyConfig(**kw))


def test_dead_man_trigger_stops_and_disengages():
    s = _safety()
    d = s(np.zeros(7), np.full(7, 0.1), trigger=True)
    assert d.moving and "engaged" in d.events and np.all(d.u > 0)
    d = s(np.zeros(7), np.full(7, 0.1), trigger=False)
    assert not d.moving and np.all(d.u == 0) and "dead-man trigger released" in d.events
    assert not s.engaged


def test_engagement_needs_the_exoskeleton_near_the_robot():
    s = _safety(engage_tol=0.15)
    far = np.zeros(7)
    far[2] = 0.5
    d = s(np.zeros(7), far, trigger=True)
    assert not d.moving and np.all(d.u == 0) and "joint 2" in d.events[-1]
    d = s(np.zeros(7), far, trigger=True)  # still far: still refused
    assert not d.moving


def test_joint_limits_clamp_the_target():
    s = _safety(limit_margin=0.05, engage_tol=10.0)
    target = np.zeros(7)
    target[4] = 5.0
    s._last = target.copy()  # not a jump
    d = s(np.zeros(7), target, trigger=True)
    assert d.target[4] == pytest.approx(1.95) and any("joint 4" in e for e in d.events)


def test_velocity_cap_keeps_the_direction():
    s = _safety(kp=4.0, speed_fraction=0.5, engage_tol=10.0)
    target = np.array([1.0, 0.5, 0, 0, 0, 0, 0])
    s._last = target.copy()
    d = s(np.zeros(7), target, trigger=True)
    np.testing.assert_allclose(d.u, [0.5, 0.25, 0, 0, 0, 0, 0])  # 4 * err scaled to 0.5 rad/s
    assert "velocity capped" in d.events


def test_a_target_jump_stops_until_repaired():
    s = _safety(max_jump=0.3)
    s(np.zeros(7), np.zeros(7), trigger=True)
    jump = np.zeros(7)
    jump[5] = 0.5
    d = s(np.zeros(7), jump, trigger=True)
    assert s.faulted and not d.moving and "joint 5" in d.events[0]
    d = s(np.zeros(7), jump, trigger=True)
    assert not d.moving  # latched
    s.reset()
    assert not s.faulted


def test_teleop_demo_in_simulation_is_recorded_as_a_dataset_episode(maze_v0, tmp_path):
    from tactic.data.storage import EpisodeStore

    env = maze_v0
    env.set_seed(0)
    env.reset()
    # start from the home pose, clear of the poles: tracking is then the loop's alone
    q_home = np.asarray(env.robot.q_home, dtype=np.float64)
    env.set_arm(q_home)
    env.begin_episode(q_home, np.random.default_rng(0))
    robot = MujocoRobot(env, reset=False)
    q0, _ = robot.read()
    dq = np.array([0.25, -0.15, 0.0, 0.2, 0.0, 0.15, -0.2])
    T = 1.0  # s of motion

    def trajectory(t):  # the operator moves smoothly from the pairing pose by dq
        a = min(max((t - 0.1) / T, 0.0), 1.0)
        return q0 + dq * (3 * a**2 - 2 * a**3)

    exo = SimulatedExoskeleton(
        trajectory,
        q0,
        THETA0,
        SIGNS,
        trigger=lambda t: 0.05 < t < 1.9,
        dt=env.cfg.control_dt,
        noise=5e-4,
        seed=0,
    )
    # paired initialisation: the first readings, held still at the pairing pose
    first = [exo.read() for _ in range(2)]
    al = pair(first, q0, SIGNS)
    tele = Teleoperator(exo, robot, al, env.robot)
    rows, actions = tele.record_episode(max_steps=200, wait_steps=20)
    assert 68 <= len(actions) <= 76 and len(rows) == len(actions) + 1
    q_end = rows[-1].get(keys.Q).double().numpy()
    np.testing.assert_allclose(q_end, q0 + dq, atol=0.03)  # the arm followed the operator
    assert max(float(r.get(keys.TACTILE).max()) for r in rows) == 0.0  # in free space
    qd_cap = 0.5 * robot.qd_max
    acts = np.stack([a.numpy() for a in actions])
    assert np.all(np.abs(acts) <= qd_cap + 1e-6)

    td = episode_from_rows(rows, actions, env.robot)
    root = tmp_path / "teleop"
    write_teleop_episode(
        root, td, env.robot, task="maze-v0", control_dt=env.cfg.control_dt, f_safe=env.cfg.f_safe
    )
    write_teleop_episode(
        root, td, env.robot, task="maze-v0", control_dt=env.cfg.control_dt, f_safe=env.cfg.f_safe
    )
    store = EpisodeStore(root, deep=True)
    assert store.names == ["expert_00000", "expert_00001"]
    ep = store[0]
    assert ep.batch_size[0] == len(rows)
    assert bool(ep.get(keys.DONE)[-1]) and not ep.get(keys.DONE)[:-1].any()
    np.testing.assert_allclose(ep.get(keys.ACTION)[:-1].numpy(), acts)
    assert float(ep.get(keys.ACTION)[-1].abs().sum()) == 0.0
    assert store.entries[0]["driver"] == "teleop"
