"""The Maze as a torchrl environment: specs, seeding, resets, bad input, contact forces."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tactic import keys
from tactic.envs import make


@pytest.fixture(scope="module")
def env():
    e = make("maze", seed=0, images=True, image_size=48)
    yield e
    e.close()


@pytest.fixture(scope="module")
def blind_env():
    e = make("maze", seed=0, images=False)
    yield e
    e.close()


def test_specs(env, blind_env):
    check_env_specs(env)
    check_env_specs(blind_env)
    td = env.reset()
    assert td.get(keys.RGB).dtype == torch.uint8 and td.get(keys.RGB).shape == (48, 48, 3)
    assert td.get(keys.DEPTH).dtype == torch.float32
    seg = td.get(keys.SEGMENTATION)
    assert set(seg.unique().tolist()) <= {keys.BACKGROUND, keys.ROBOT, keys.OBJECT}
    assert (seg == keys.ROBOT).any() and (seg == keys.OBJECT).any()
    prox = td.get(keys.PROXIMITY)
    assert prox.min() >= 0 and prox.max() <= 1
    assert (prox[seg != keys.ROBOT] == 0).all() or td.get(keys.TACTILE).max() > 2
    assert td.get(keys.TACTILE).shape == (168,)  # the simulated skin over every link
    assert keys.RGB not in blind_env.reset()
    assert make("maze-v0", seed=0, images=False).reset().get(keys.TACTILE).shape == (22,)


def test_unknown_task():
    with pytest.raises(KeyError, match="known tasks"):
        make("mazee")


def test_seeding_is_deterministic(blind_env):
    def episode(seed):
        blind_env.set_seed(seed)
        td = blind_env.reset()
        layout = blind_env.layout["poles"].copy()
        gen = torch.Generator().manual_seed(1)
        actions = (torch.rand(15, 7, generator=gen) * 2 - 1) * 0.8
        qs = []
        for a in actions:
            td.set(keys.ACTION, a)
            td = blind_env.step(td)["next"]
            qs.append(td.get(keys.Q).clone())
        return layout, td.get(keys.GOAL_POS).clone(), torch.stack(qs)

    l1, g1, q1 = episode(3)
    l2, g2, q2 = episode(3)
    l3, g3, _ = episode(4)
    assert np.array_equal(l1, l2) and torch.equal(g1, g2) and torch.equal(q1, q2)
    assert not np.array_equal(l1, l3) and not torch.equal(g1, g3)


def test_reset_restores_start(blind_env):
    blind_env.set_seed(5)
    td0 = blind_env.reset()
    td = td0.clone()
    for _ in range(5):
        td.set(keys.ACTION, torch.full((7,), 0.5))
        td = blind_env.step(td)["next"]
    assert not torch.allclose(td.get(keys.Q), td0.get(keys.Q))
    blind_env.set_seed(5)
    td1 = blind_env.reset()
    assert torch.equal(td1.get(keys.Q), td0.get(keys.Q))
    assert torch.equal(td1.get(keys.QD), torch.zeros(7))
    assert not td1.get(keys.DONE).item()


def test_goal_is_reachable_and_consistent(blind_env):
    blind_env.set_seed(7)
    td = blind_env.reset()
    p, _ = blind_env.robot.ee_pose(td.get(keys.GOAL_Q).double())
    assert torch.allclose(p.float(), td.get(keys.GOAL_POS), atol=1e-5)
    # the goal configuration is (nearly) collision-free after clearing
    blind_env.place_poles(blind_env.layout["poles"])
    blind_env.set_arm(blind_env.goal_q)
    pens = [pen for _, pen, _ in blind_env.robot_pole_penetrations()]
    assert max(pens, default=0.0) <= blind_env.cfg.goal_clearance + 1e-3


def test_bad_actions(blind_env):
    blind_env.set_seed(0)
    td = blind_env.reset()
    qpos = blind_env.data.qpos.copy()
    for bad in (float("nan"), float("inf"), -float("inf")):
        a = torch.zeros(7)
        a[2] = bad
        td.set(keys.ACTION, a)
        with pytest.raises(ValueError, match="NaN or inf"):
            blind_env.step(td)
        assert np.array_equal(blind_env.data.qpos, qpos)  # untouched
    td.set(keys.ACTION, torch.full((7,), 10.0))
    out = blind_env.step(td)["next"]
    assert out.get(keys.ACTION_CLIPPED).item()
    qd = out.get(keys.QD)
    assert (qd.abs() <= blind_env.robot.qd_max.float() * 1.05).all()
    td = out.clone()
    td.set(keys.ACTION, torch.zeros(7))
    assert not blind_env.step(td)["next"].get(keys.ACTION_CLIPPED).item()


def test_velocity_tracking(blind_env):
    """Free-space commands are tracked by the impedance law."""
    blind_env.set_seed(11)
    td = blind_env.reset()
    u = torch.tensor([0.3, -0.2, 0.2, 0.3, -0.3, 0.2, 0.4])
    for _ in range(12):
        td.set(keys.ACTION, u)
        td = blind_env.step(td)["next"]
    if td.get(keys.TACTILE).max() == 0 and td.get(keys.UNSENSED_FORCE).item() == 0:
        assert torch.allclose(td.get(keys.QD), u, atol=0.05)


def test_pushing_into_poles_gives_bounded_forces(blind_env):
    """Drive straight at the goal through the poles: contact happens, forces stay bounded."""
    peak, contact_steps = 0.0, 0
    for seed in range(3):
        blind_env.set_seed(seed)
        td = blind_env.reset()
        goal = td.get(keys.GOAL_Q)
        for _ in range(120):
            td.set(keys.ACTION, (2.0 * (goal - td.get(keys.Q))).clamp(-1.2, 1.2))
            td = blind_env.step(td)["next"]
            total = td.get(keys.TACTILE).sum().item() + td.get(keys.UNSENSED_FORCE).item()
            contact_steps += total > 0
            peak = max(peak, total)
            assert np.isfinite(blind_env.data.qpos).all()
    assert contact_steps > 0
    assert peak < 300.0  # N: bounded by the compliant law, never an explosion


@pytest.mark.parametrize("name", ["maze-dynamic", "maze-v0-dynamic"])
def test_dynamic_poles_move(name):
    e = make(name, seed=2, images=False)
    v, A = e.cfg.dyn_speed, e.cfg.dyn_amplitude
    td = e.reset()
    start = e.data.mocap_pos[e.ix.pole_mocap[e.dynamic_poles]].copy()
    for _ in range(40):  # 1 s at speed v
        td.set(keys.ACTION, torch.zeros(7))
        td = e.step(td)["next"]
    moved = np.abs(e.data.mocap_pos[e.ix.pole_mocap[e.dynamic_poles]] - start)
    assert len(e.dynamic_poles) == 4
    # at most v * 1 s (less where the triangle wave turned around), only along y
    assert (moved[:, 1] <= v + 1e-4).all() and moved[:, 1].mean() > 0.5 * v
    assert np.allclose(moved[:, [0, 2]], 0)
    home = e.pole_home[e.dynamic_poles]
    for _ in range(200):  # 5 s more: never beyond the amplitude
        td.set(keys.ACTION, torch.zeros(7))
        td = e.step(td)["next"]
        off = e.data.mocap_pos[e.ix.pole_mocap[e.dynamic_poles]] - home
        assert (np.abs(off[:, 1]) <= A + 1e-9).all()
    e.close()


def test_v1_blockers_sit_on_the_straight_path_and_are_stiff():
    """The redesigned layout: a blocker on the straight joint path, poles of three kinds."""
    e = make("maze", seed=5, images=False)
    e.reset()
    lay, cfg = e.layout, e.cfg
    assert len(lay["blockers"]) == cfg.n_blockers == 1
    assert lay["stiffness"][0] in (cfg.k_rigid, cfg.k_stiff)
    assert set(np.unique(lay["stiffness"])) <= {cfg.k_rigid, cfg.k_stiff, cfg.k_soft}
    assert e.straight_line_collides()
    # the compiled hinges carry the layout's stiffness, and the camera sees the kinds
    k = e.model.jnt_stiffness[e.ix.pole_joints[:, 0]]
    np.testing.assert_array_equal(k, lay["stiffness"])
    soft = int(np.flatnonzero(lay["stiffness"] == cfg.k_soft)[0])
    assert not np.allclose(
        e.model.geom_rgba[e.ix.pole_geoms[0]], e.model.geom_rgba[e.ix.pole_geoms[soft]]
    )
    # start free of contact, goal within the clearance
    for q, tol in ((lay["q_start"], 0.0), (lay["q_goal"], cfg.goal_clearance + 1e-6)):
        e.place_poles(lay["poles"])
        e.set_arm(q)
        assert all(pen <= tol for _, pen, _ in e.robot_pole_penetrations())
    assert e.task.max_steps == 2400 and e.task.skin == "sim"
    e.close()


def test_goal_observation(env):
    env.set_seed(4)
    td = env.reset()
    qpos = env.data.qpos.copy()
    g = env.goal_observation()
    assert torch.allclose(g.get(keys.Q), td.get(keys.GOAL_Q), atol=1e-6)
    assert g.get(keys.RGB).shape == td.get(keys.RGB).shape
    assert not torch.equal(g.get(keys.RGB), td.get(keys.RGB))
    assert np.array_equal(env.data.qpos, qpos)  # state restored
    td.set(keys.ACTION, torch.zeros(7))
    env.step(td)  # and the episode goes on


def test_start_configuration_is_contact_free(blind_env):
    for seed in range(15):
        blind_env.set_seed(seed)
        blind_env.reset()
        blind_env.set_arm(blind_env.layout["q_start"])
        pens = [pen for _, pen, _ in blind_env.robot_pole_penetrations()]
        assert max(pens, default=-1.0) <= 1e-4, seed


def test_two_pass_render_equals_the_public_three_pass_render(env):
    """The fast camera path (one segmentation-mode pass read for ids and depth) must give
    exactly the images of mujoco.Renderer's RGB, depth and segmentation modes."""
    env.set_seed(4)
    td = env.reset()
    env.step(td.set(keys.ACTION, torch.full((7,), 0.3)))
    fast = env.camera.render(env.data)
    ref = env.camera.render_reference(env.data)
    assert set(fast) == set(ref) == {"rgb", "depth", "segmentation"}
    for k in ref:
        np.testing.assert_array_equal(fast[k], ref[k], err_msg=k)
    assert (fast["depth"] > 0).mean() > 0.5 and len(np.unique(fast["segmentation"])) >= 2


def test_task_spec_follows_the_config():
    e = make("maze", seed=0, images=False, f_safe=10.0, max_steps=40)
    spec = e.task
    assert (spec.name, spec.robot, spec.n_dof, spec.n_taxels) == ("maze", "kinova3", 7, 168)
    assert (spec.f_safe, spec.f_min, spec.control_dt, spec.max_steps) == (10.0, 2.0, 0.025, 40)
    assert spec.goal_keys == (keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q)
    for name in ("maze-dynamic", "maze-v0", "maze-v0-dynamic"):
        assert make(name, seed=0, images=False).task.name == name
    td = e.reset()
    td.set(keys.ACTION, torch.zeros(7))
    e.cfg.f_safe = 0.0  # the flag reads the live config
    assert e.task.f_safe == 0.0
    e.close()


def test_make_is_strict_about_options():
    with pytest.raises(TypeError, match="unknown Maze option"):
        make("maze", f_saf=10.0)
    with pytest.raises(TypeError, match="unknown Maze option"):
        make("maze-dynamic", seed=0, bogus=1)


def test_a_tasks_planner_settings_reach_the_task_and_its_controllers():
    from tactic.planners.controller import make_controller
    from tactic.planners.overrides import parse_overrides

    assert make("maze", images=False).task.planner == ()  # HybridConfig's defaults
    tuned = parse_overrides(["hybrid.w_goal=320", "hybrid.lambda_v=100"])
    task = make("maze", images=False, planner=tuned).task
    assert task.planner == tuned
    ctrl = make_controller("tactic", task=task)
    assert ctrl.mppi.cost.cfg.w_goal == 320.0
    assert ctrl.mppi.model.cfg.lambda_v == 100.0 and ctrl.mppi.terminal is not None
    assert make_controller("tactic-k", task=task).mppi.cfg.n_particles == 100  # no hybrid
