"""Normalisation statistics, contact runs and the k_spr fit against independent references."""

import numpy as np
import torch

from tactic import keys
from tactic.data.schema import STAT_KEYS
from tactic.data.stats import contact_segments, fit_k_spr, normalization_stats
from tactic.testing.data import synthetic_episode


def test_normalization_stats_match_numpy():
    eps = [synthetic_episode(n, image_size=None, seed=n) for n in (7, 12, 3)]
    stats = normalization_stats(eps)
    for name, key in STAT_KEYS.items():
        if name == "action":  # the final row of each episode holds no executed command
            x = np.concatenate([e.get(key).numpy()[:-1] for e in eps])
        else:
            x = np.concatenate([e.get(key).numpy() for e in eps])
        x = x.astype(np.float64)
        np.testing.assert_allclose(stats[name]["mean"], x.mean(0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(stats[name]["std"], np.maximum(x.std(0), 1e-6), rtol=1e-5)
        np.testing.assert_allclose(stats[name]["min"], x.min(0))
        np.testing.assert_allclose(stats[name]["max"], x.max(0))
        assert stats[name]["count"] == len(x)


def test_constant_dimensions_get_the_std_floor():
    e = synthetic_episode(5, image_size=None)
    e.set(keys.TACTILE, torch.zeros_like(e.get(keys.TACTILE)))
    stats = normalization_stats([e], min_std=1e-3)
    assert np.allclose(stats["tactile"]["std"], 1e-3)


def test_contact_segments():
    f = np.array([0, 3, 3, 0, 0, 3, 0, 0, 0, 0, 3, 3, 3])
    assert contact_segments(f, 2.0, 80) == [(1, 3), (5, 6), (10, 13)]
    assert contact_segments(f, 2.0, 80, max_gap=2) == [(1, 6), (10, 13)]
    assert contact_segments(f, 2.0, 2) == [(1, 3), (5, 6), (10, 12), (12, 13)]
    assert contact_segments(np.zeros(4), 2.0, 80) == []


def test_k_spr_recovers_a_known_spring(robot):
    """Forces generated as F_onset + k * compression (the planner's model) give back k."""
    from tactic.calibration import compression_from_trajectory

    k_true, taxel, T = 300.0, 9, 40
    g = torch.Generator().manual_seed(0)
    q0 = torch.tensor([0.0, 0.6, 3.14, -1.2, 0.0, -1.0, 1.57], dtype=torch.float64)
    # move against the taxel's normal (into the contact): joint steps along -Jn
    jn = robot.normal_jacobians(q0, [taxel])[0]
    steps = -0.002 * jn / jn.norm() + 1e-4 * torch.randn(T, 7, generator=g, dtype=torch.float64)
    q = (q0 + torch.cumsum(steps, 0)).numpy()
    delta = compression_from_trajectory(q, 0, robot=robot, taxel=taxel)
    force = np.zeros((T, robot.n_taxels))
    force[:, taxel] = 3.0 + k_true * delta
    td = synthetic_episode(T, image_size=None)
    td.set(keys.Q, torch.as_tensor(q, dtype=torch.float32))
    td.set(keys.TACTILE, torch.as_tensor(force, dtype=torch.float32))
    fit = fit_k_spr([td], robot=robot, f_min=2.0)
    assert fit["n_segments"] == 1
    assert abs(fit["k_spr"] - k_true) < 0.02 * k_true  # float32 q storage costs a little
    assert fit["rms"] < 0.2
