"""k_spr calibration: the spring fit, the planner's compression model, one simulated push."""

import numpy as np
import pytest
import torch

from tactic.calibration import (
    PushConfig,
    accumulate_compression,
    compression_from_trajectory,
    contact_onset,
    fit_from_pushes,
    fit_spring_stiffness,
    simulate_pushes,
)


# ----------------------------------------------------------------------------- the fit
def test_fit_recovers_known_stiffness_like_lstsq():
    rng = np.random.default_rng(0)
    k_true, noise = 320.0, 0.2
    d = rng.uniform(0.0, 0.03, 400)
    f = k_true * d + rng.normal(0.0, noise, d.shape)
    # samples out of contact: no force or no compression, must be ignored
    d = np.concatenate([d, np.zeros(20), rng.uniform(0, 0.03, 20)])
    f = np.concatenate([f, rng.uniform(1.0, 5.0, 20), np.zeros(20)])
    fit = fit_spring_stiffness(d, f)
    keep = (f > 0.5) & (d > 0)
    ref, *_ = np.linalg.lstsq(d[keep, None], f[keep], rcond=None)
    assert fit["n"] == keep.sum()
    assert fit["k_spr"] == pytest.approx(ref[0], rel=1e-10)
    assert fit["k_spr"] == pytest.approx(k_true, rel=0.02)
    res = f[keep] - ref[0] * d[keep]
    assert fit["rms"] == pytest.approx(np.sqrt(np.mean(res**2)), rel=1e-10)
    assert fit["rms"] == pytest.approx(noise, rel=0.15)
    assert 0.95 < fit["r2"] <= 1.0
    assert fit["intercept"] == 0.0


def test_fit_with_intercept_and_offset():
    rng = np.random.default_rng(1)
    d = rng.uniform(0.001, 0.02, 200)
    onset_force = rng.uniform(2.0, 3.0, 200)
    f = onset_force + 150.0 * d + 0.7  # a 0.7 N bias left after removing the onset force
    affine = fit_spring_stiffness(d, f, through_origin=False, force_offset=onset_force)
    ref, *_ = np.linalg.lstsq(np.column_stack([d, np.ones_like(d)]), f - onset_force, rcond=None)
    assert affine["k_spr"] == pytest.approx(ref[0]) and affine["k_spr"] == pytest.approx(150.0)
    assert affine["intercept"] == pytest.approx(0.7)
    assert affine["rms"] == pytest.approx(0.0, abs=1e-9) and affine["r2"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least 2"):
        fit_spring_stiffness(np.zeros(5), np.ones(5))


# ------------------------------------------------------------------------ compression
def test_accumulate_compression_by_hand():
    # displacements along the normal (positive = separation), mm
    dx = torch.tensor([-1.0, -2.0, 0.5, 4.0, -1.0], dtype=torch.float64)
    # 1, 1+2, 3-0.5, max(0, 2.5-4) = 0 (the clamp), 0+1
    expected = torch.tensor([1.0, 3.0, 2.5, 0.0, 1.0], dtype=torch.float64)
    assert torch.allclose(accumulate_compression(dx), expected)
    # starting compressed (the planner's delta_t = F_t / k_spr)
    expected0 = torch.tensor([3.0, 5.0, 4.5, 0.5, 1.5], dtype=torch.float64)
    assert torch.allclose(accumulate_compression(dx, 2.0), expected0)


def test_accumulate_compression_matches_a_loop():
    g = torch.Generator().manual_seed(0)
    dx = torch.randn(4, 3, 50, generator=g, dtype=torch.float64) * 1e-3  # (B, K, T)
    d0 = torch.rand(4, 3, generator=g, dtype=torch.float64) * 2e-3
    out = accumulate_compression(dx, d0)
    ref = torch.empty_like(dx)
    prev = d0.clone()
    for i in range(dx.shape[-1]):
        prev = torch.clamp(prev - dx[..., i], min=0.0)
        ref[..., i] = prev
    assert torch.allclose(out, ref, atol=1e-15)
    assert (out == 0).any()  # the clamp was exercised


def test_compression_from_trajectory_by_hand():
    n = 7
    Jn = np.zeros((6, n))
    Jn[:, 0] = 0.5  # m/rad: only joint 0 moves the taxel along its normal
    q = np.zeros((6, n))
    q[:, 0] = np.cumsum([0.0, -2e-3, -4e-3, 1e-3, 8e-3, -2e-3])  # dx = 0.5 * dq
    # dx = -1, -2, +0.5, +4, -1 mm from step 1 on
    d = compression_from_trajectory(q, onset=0, Jn=Jn)
    assert np.allclose(d, [0.0, 1e-3, 3e-3, 2.5e-3, 0.0, 1e-3])
    # onset later: nothing before (and at) onset, then 0.5 away -> 0, 4 away -> 0, 1 in -> 1
    d = compression_from_trajectory(q, onset=2, Jn=Jn)
    assert np.allclose(d, [0.0, 0.0, 0.0, 0.0, 0.0, 1e-3])
    with pytest.raises(ValueError):
        compression_from_trajectory(q, onset=6, Jn=Jn)
    with pytest.raises(ValueError):
        compression_from_trajectory(q, onset=0)


def test_compression_from_robot_is_motion_along_the_onset_normal(robot):
    """Into a surface along the frozen normal: delta = displacement of the pad (FK only)."""
    k = 8
    q0 = torch.tensor([0.3, 0.6, 2.8, -1.2, 0.4, -0.7, 1.2], dtype=torch.float64)
    jn = robot.normal_jacobians(q0, [k])[0]
    u = -jn / (jn @ jn)  # moves the pad into the surface at 1 m per unit
    s = torch.linspace(0.0, 0.02, 201, dtype=torch.float64)[:, None]  # 2 cm in 0.1 mm steps
    q = q0 + s * u  # (T, 7)
    onset = 50
    d = compression_from_trajectory(q.numpy(), onset, robot=robot, taxel=k)
    p, n_out = robot.taxel_poses(q, [k])
    along = ((p[:, 0] - p[onset, 0]) @ n_out[onset, 0]).numpy()  # into the object, m
    assert np.all(d[: onset + 1] == 0)
    assert np.allclose(d[onset:], along[onset:], atol=2e-5)
    assert d[-1] == pytest.approx(0.015, rel=0.05)
    # and with the rows given explicitly: normal frozen at onset, Jacobian at each q
    J = robot.taxel_jacobians(q, [k])[:, 0]  # (T, 3, 7)
    rows = torch.einsum("i,tij->tj", -n_out[onset, 0], J).numpy()
    assert np.allclose(compression_from_trajectory(q.numpy(), onset, Jn=rows), d)


def test_contact_onset():
    assert contact_onset(np.array([0.0, 1.0, 2.0, 2.5, 1.0]), f_min=2.0) == 3
    assert contact_onset(np.zeros(4)) is None


# -------------------------------------------------------------------------- simulation
def test_one_simulated_push_gives_a_positive_spring():
    from tactic.envs import make

    env = make("maze-v0", seed=0, images=False)  # the 22-pad skin the k_spr fit is for
    cfg = PushConfig()
    pushes = simulate_pushes(1, seed=0, cfg=cfg, env=env)
    T = round(cfg.duration / env.cfg.control_dt)
    assert pushes["q"].shape == (1, T + 1, 7) and pushes["force"].shape == (1, T + 1, 22)
    k = int(pushes["taxel"][0])
    assert pushes["force"][0, :, k].max() > cfg.f_min  # the intended pad was pressed
    assert pushes["force"][0, 0].max() == 0  # and not at the start
    res = fit_from_pushes(pushes, robot=env.robot)
    assert res["n_pushes"] == 1 and res["pads"] == [k]
    # 10 samples: the contact slides off the pad's edge after step 29 and is then (correctly,
    # since the pad-frame fix of Skin.attribute) unsensed
    assert res["n"] >= 10 and res["k_spr"] > 0 and res["r2"] > 0.9
    t0 = contact_onset(pushes["force"][0, :, k])
    d = compression_from_trajectory(pushes["q"][0], t0, robot=env.robot, taxel=k)
    assert d.max() > 1e-3  # m
    # deterministic per seed, whatever the environment did before
    again = simulate_pushes(1, seed=0, cfg=cfg, env=env)
    assert np.array_equal(again["q"], pushes["q"])
    assert np.array_equal(again["force"], pushes["force"])
    env.close()
