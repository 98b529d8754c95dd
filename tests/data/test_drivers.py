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
