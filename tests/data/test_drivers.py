"""Random play's moving reference and noise, on plain arrays (no simulator)."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.data.drivers import PathReference, RandomPlay, RandomPlayConfig, make_driver


def test_path_reference_moves_by_arc_length():
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    ref = PathReference(path)
    assert ref.length == pytest.approx(7.0)
    q, t = ref.at(1.5)
    np.testing.assert_allclose(q, [1.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(t, [1.0, 0.0], atol=1e-12)
    q, t = ref.at(5.0)
    np.testing.assert_allclose(q, [3.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(t, [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ref.at(100.0)[0], path[-1])
    np.testing.assert_allclose(ref.at(-1.0)[0], path[0])


class _Env:
    qd_max = np.full(7, 1.39)


def test_random_play_noise_is_smooth_and_bounded():
    cfg = RandomPlayConfig(noise_std=(0.3, 0.3), drift_speed=(0.2, 0.2), pause_prob=0.0)
    rp = RandomPlay(cfg, dt=0.025)
    path = np.stack([np.zeros(7), np.full(7, 0.5)])
    rp.reset(_Env(), path, np.random.default_rng(0))
    td = TensorDict({keys.Q: torch.zeros(7)}, [])
    u = np.stack([rp(td).numpy() for _ in range(4000)])  # q held at the start
    assert np.abs(u).max() <= 1.39 + 1e-6
    noise = u - u.mean(0)
    # OU: stationary std sigma, lag-1 correlation exp(-dt / tau)
    assert noise.std() == pytest.approx(0.3, rel=0.15)
    lag1 = (noise[1:] * noise[:-1]).mean() / noise.var()
    assert lag1 == pytest.approx(np.exp(-0.025 / cfg.noise_tau), abs=0.03)


def test_unknown_driver_lists_known():
    with pytest.raises(KeyError, match="random"):
        make_driver("teleop")


QD_MAX = np.array([1.39, 1.39, 1.39, 1.39, 1.22, 1.22, 1.22])  # kinova3, rad/s


class _Kinova:
    qd_max = QD_MAX


def test_random_play_at_the_limit_reaches_but_never_exceeds_qd_max():
    from tactic.data.presets import PAPER_RANDOM_PLAY

    rp = RandomPlay(PAPER_RANDOM_PLAY, dt=0.025)
    path = np.stack([np.zeros(7), np.full(7, 0.8)])
    rp.reset(_Kinova(), path, np.random.default_rng(3))
    q = np.zeros(7)
    us = []
    for _ in range(1200):  # one 30 s episode, the arm following its commands
        u = rp(TensorDict({keys.Q: torch.as_tensor(q)}, [])).numpy().astype(float)
        us.append(u)
        q = q + 0.025 * u
    u = np.abs(np.stack(us))
    assert (u <= QD_MAX + 1e-6).all()
    assert (u.max(0) > 0.8 * QD_MAX).any()
    # a fraction of the limits is honoured too
    cfg = RandomPlayConfig(**{**vars(PAPER_RANDOM_PLAY), "qd_fraction": 0.5})
    rp = RandomPlay(cfg, dt=0.025)
    rp.reset(_Kinova(), path, np.random.default_rng(3))
    td = TensorDict({keys.Q: torch.zeros(7)}, [])
    u = np.abs(np.stack([rp(td).numpy() for _ in range(400)]))
    assert (u <= 0.5 * QD_MAX + 1e-6).all() and (u.max(0) > 0.45 * QD_MAX).any()
    rng = np.random.default_rng()
    with pytest.raises(ValueError, match="qd_fraction"):
        RandomPlay(RandomPlayConfig(qd_fraction=1.5)).reset(_Kinova(), path, rng)


def test_cruising_tracker_moves_at_the_episode_speed():
    from tactic.data.drivers import PathTracker, TrackConfig

    path = np.stack([np.zeros(7), np.eye(7)[0]])  # joint 1 alone, 1 rad
    speeds = {}
    for cruise in (False, True):
        tr = PathTracker(TrackConfig(speed=(1.3, 1.3), cruise=cruise))
        tr.reset(_Kinova(), path, np.random.default_rng(0))
        speeds[cruise] = np.linalg.norm(tr.velocity(np.zeros(7)))
        # near the goal it settles with the capped P command (no overshoot at cruise speed)
        tr.i = len(tr.wp) - 1
        assert np.linalg.norm(tr.velocity(0.99 * np.eye(7)[0])) < 0.1
    assert speeds[True] == pytest.approx(1.3)
    # kp times the target's lead (a few waypoint spacings) bounds the plain P command
    assert speeds[False] < 0.7


def test_preset_fingerprints_ignore_new_driver_fields_at_their_defaults():
    from tactic.data.presets import preset

    fp = preset("small").fingerprint()
    assert "cruise" not in fp["track"] and "qd_fraction" not in fp["random_play"]
    paper = preset("paper")
    assert (paper.n_expert, paper.n_random, paper.task) == (125, 125, "maze")
    assert paper.expert_seconds == paper.random_seconds == 30.0
    fp = paper.fingerprint()
    assert fp["track"]["cruise"] is True
    assert max(paper.random_play.noise_std) <= QD_MAX.min()  # "up to the limits", clipped there
    # every call builds its own driver configurations (no shared mutable defaults)
    assert preset("paper").track is not paper.track
