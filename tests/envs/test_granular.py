"""Granular as a torchrl environment: specs, seeding, layouts, the Chamfer success predicate."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tactic import keys
from tactic.envs import make
from tactic.envs.granular import pile_radius, tool_length
from tactic.eval.metrics import chamfer_distance_np


@pytest.fixture(scope="module")
def env():
    e = make("granular", seed=0, images=False)
    yield e
    e.close()


def test_specs_shapes_and_camera():
    e = make("granular", seed=1, images=True, image_size=32)
    check_env_specs(e)
    td = e.reset()
    n, ns, N = e.robot.n_dof, e.robot.n_taxels, e.n_particles
    assert (n, ns, N) == (7, 291, 200)
    for key, shape in ((keys.Q, (n,)), (keys.TACTILE, (ns,)), (keys.GOAL_Q, (n,)),
                       (keys.GOAL_POS, (3,)), (keys.GOAL_PARTICLES, (N, 3)),
                       (keys.PARTICLES, (N, 3)), (keys.RGB, (32, 32, 3))):  # fmt: skip
        assert td.get(key).shape == shape, key
    # the top-down camera sees the particles (objects) and the arm
    seg = td.get(keys.SEGMENTATION)
    assert (seg == keys.OBJECT).sum() > 20 and (seg == keys.ROBOT).any()
    assert e.task.name == "granular" and e.task.robot == "panda"
    assert e.task.goal_keys == (keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q, keys.GOAL_PARTICLES)
    assert (e.task.control_dt, e.task.max_steps, e.task.checkpoints) == (0.025, 1200, "granular")
    assert e.n_sub == 25  # 40 Hz commands over the 1 kHz impedance loop, as every task
    e.close()


def test_blind_specs(env):
    check_env_specs(env)
    assert keys.RGB not in env.reset()


def test_unknown_option_is_an_error():
    with pytest.raises(TypeError, match="n_particle"):
        make("granular", n_particle=10)
    with pytest.raises(ValueError, match="solver"):
        make("granular", images=False, n_particles=5, solver="PGS")


def _episode(env, seed):
    env.set_seed(seed)
    td = env.reset()
    lay = {k: np.copy(v) for k, v in env.layout.items()}
    gen = torch.Generator().manual_seed(1)
    out = []
    for a in torch.rand(8, 7, generator=gen) * 2 - 1:
        td = env.step(td.set(keys.ACTION, a))["next"]
        out.append(torch.cat([td.get(keys.Q), td.get(keys.PARTICLES).flatten()]))
    return lay, torch.stack(out)


def test_seeding_is_deterministic(env):
    l1, s1 = _episode(env, 3)
    l2, s2 = _episode(env, 3)
    l3, _ = _episode(env, 4)
    assert l1.keys() == l2.keys() and all(np.array_equal(l1[k], l2[k]) for k in l1)
    assert torch.equal(s1, s2)
    assert not np.array_equal(l1["particles_start"], l3["particles_start"])
    assert not np.array_equal(l1["target"], l3["target"])


def test_layout_contract(env):
    c, r = env.cfg, env.cfg.scene.particle_radius
    for seed in range(5):
        env.set_seed(seed)
        td = env.reset()
        lay = env.layout
        start, target = lay["particles_start"], lay["target"]
        np.testing.assert_allclose(env.particle_positions(), start, atol=1e-12)
        # no two spheres overlap, all lie on the table inside the workspace
        for pts in (start, target):
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts))
            assert d.min() >= 2 * r - 1e-9
            np.testing.assert_allclose(pts[:, 2], r)
        assert (start[:, 0] >= c.workspace_x[0] - 1e-9).all()
        assert (start[:, 0] <= c.workspace_x[1] + 1e-9).all()
        assert (np.abs(start[:, 1]) <= c.workspace_y[1] + 1e-9).all()
        # the pile: round, packed, away from where the particles start
        centre = lay["target_centre"][:2]
        assert np.linalg.norm(centre - start[:, :2].mean(0)) >= c.min_target_shift
        radius = np.linalg.norm(target[:, :2] - centre, axis=1).max()
        assert radius <= pile_radius(env.n_particles, r, c.lattice_spacing) + 2 * env.spacing
        # the goal pose: the paddle's bottom over the pile's centre at the hover height
        p, R = env.robot.ee_pose(td.get(keys.GOAL_Q).double())
        tip = p.numpy() + R.numpy()[:, 2] * tool_length(c.scene)
        np.testing.assert_allclose(tip, [*centre, c.hover_height], atol=2e-3)
        torch.testing.assert_close(p.float(), td.get(keys.GOAL_POS), atol=1e-5, rtol=0)


def test_goal_distance_is_the_chamfer_distance_and_success_needs_the_pile(env):
    thr = env.cfg.success_chamfer
    for seed in range(5):  # doing nothing is no success: every start is far from its pile
        env.set_seed(seed)
        td = env.reset()
        d = float(td.get(keys.GOAL_DIST))
        assert d == pytest.approx(
            chamfer_distance_np(env.layout["particles_start"], env.layout["target"]), rel=1e-6
        )
        assert d > 1.4 * thr and not td.get(keys.SUCCESS).item()
    # the particles on the pile: Chamfer 0, success; a sphere moved off by 0.2 m: still in
    env.set_particles(env.target)
    assert env.evaluate() == (True, 0.0)
    moved = env.target.copy()
    moved[0, 0] += 0.2
    env.set_particles(moved)
    ok, d = env.evaluate()
    assert ok and d == pytest.approx(chamfer_distance_np(moved, env.target))
    # the threshold decides; a success ends the episode as terminated
    env.set_seed(2)
    td = env.reset()
    env.cfg.success_chamfer = float(td.get(keys.GOAL_DIST)) + 1e-3
    try:
        out = env.step(td.set(keys.ACTION, torch.zeros(7)))["next"]
        assert out.get(keys.SUCCESS).item() and out.get(keys.TERMINATED).item()
    finally:
        env.cfg.success_chamfer = thr


def test_goal_observation_restores_the_state(env):
    env.set_seed(1)
    td = env.reset()
    td = env.step(td.set(keys.ACTION, torch.full((7,), 0.3)))["next"]
    qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
    g = env.goal_observation()
    torch.testing.assert_close(g.get(keys.Q).double(), torch.as_tensor(env.goal_q), atol=1e-6,
                               rtol=0)  # fmt: skip
    np.testing.assert_array_equal(env.data.qpos, qpos)
    np.testing.assert_array_equal(env.data.qvel, qvel)
