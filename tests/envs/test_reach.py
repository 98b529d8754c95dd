"""Tabletop Reach as a torchrl environment: specs, seeding, layouts, the success predicate."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tactic import keys
from tactic.envs import make
from tactic.envs.reach import BOX, CYLINDER


@pytest.fixture(scope="module")
def env():
    e = make("reach", seed=0, images=False)
    yield e
    e.close()


def test_specs_and_shapes():
    e = make("reach", seed=1, images=True, image_size=32)
    check_env_specs(e)
    td = e.reset()
    n, ns = e.robot.n_dof, e.robot.n_taxels
    assert (n, ns) == (7, 291)
    for key, shape in ((keys.Q, (n,)), (keys.QD, (n,)), (keys.TACTILE, (ns,)),
                       (keys.GOAL_Q, (n,)), (keys.GOAL_POS, (3,)), (keys.GOAL_QUAT, (4,)),
                       (keys.RGB, (32, 32, 3)), (keys.DEPTH, (32, 32))):  # fmt: skip
        assert td.get(key).shape == shape, key
    seg = td.get(keys.SEGMENTATION)
    assert (seg == keys.ROBOT).any() and (seg == keys.OBJECT).any()  # the arm and the blocks
    td.set(keys.ACTION, torch.zeros(n))
    out = e.step(td)["next"]
    assert out.get(keys.RGB).dtype == torch.uint8 and out.get(keys.REWARD).shape == (1,)
    assert e.task.checkpoints == "reach" and e.task.robot == "panda"
    assert e.task.goal_keys == (keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q)
    assert (e.task.control_dt, e.task.max_steps, e.task.skin) == (0.025, 1200, "sim")
    e.close()


def test_blind_specs(env):
    check_env_specs(env)
    assert keys.RGB not in env.reset()


def test_seeding_is_deterministic(env):
    def episode(seed):
        env.set_seed(seed)
        td = env.reset()
        lay = {k: np.copy(v) for k, v in env.layout.items()}
        gen = torch.Generator().manual_seed(1)
        qs = []
        for a in (torch.rand(10, 7, generator=gen) * 2 - 1) * 1.5:
            td.set(keys.ACTION, a)
            td = env.step(td)["next"]
            qs.append(td.get(keys.Q).clone())
        return lay, torch.stack(qs)

    l1, q1 = episode(3)
    l2, q2 = episode(3)
    l3, _ = episode(4)
    assert l1.keys() == l2.keys() and all(np.array_equal(l1[k], l2[k]) for k in l1)
    assert torch.equal(q1, q2)
    assert not np.array_equal(l1["cube_target"], l3["cube_target"])


def test_layout_contract(env):
    """Start and target on opposite sides, a blocker on the straight line, clear endpoints."""
    c = env.cfg
    for seed in range(6):
        env.set_seed(seed)
        td = env.reset()
        lay = env.layout
        s, t = lay["cube_start"], lay["cube_target"]
        assert np.sign(s[1]) == -np.sign(t[1])
        np.testing.assert_allclose(env.cube_position(), s, atol=1e-3)  # IK reached the start
        np.testing.assert_allclose(env.cube_target, t, atol=1e-3)
        # the goal entries are the hand's pose at q_goal (forward kinematics)
        p, _ = env.robot.ee_pose(td.get(keys.GOAL_Q).double())
        torch.testing.assert_close(p.float(), td.get(keys.GOAL_POS), atol=1e-5, rtol=0)
        used = np.flatnonzero(lay["obstacle_used"])
        assert len(lay["blockers"]) == c.n_blockers and set(lay["blockers"]) <= set(used)
        assert 1 + c.n_distractors[0] <= len(used) <= 1 + c.n_distractors[1]
        for b in lay["blockers"]:  # on the start-target line, taller than the cube flies
            xy = lay["obstacle_pos"][b, :2]
            d, e = t[:2] - s[:2], xy - s[:2]
            frac = float(e @ d / (d @ d))
            assert c.blocker_s[0] - 1e-9 <= frac <= c.blocker_s[1] + 1e-9
            assert abs(d[0] * e[1] - d[1] * e[0]) / np.linalg.norm(d) < 1e-9
            assert 2 * lay["obstacle_size"][b, 2] >= c.height[0]
        for q in (lay["q_start"], lay["q_goal"]):  # both keep the clearance
            env.set_arm(q)
            assert not env.robot_obstacle_contacts(c.clearance - 1e-4), seed
        assert env.straight_line_collides("ee")


def test_success_predicate(env):
    env.set_seed(2)
    td = env.reset()
    assert not td.get(keys.SUCCESS).item()
    assert td.get(keys.GOAL_DIST).item() == pytest.approx(
        np.linalg.norm(env.layout["cube_start"] - env.cube_target), abs=2e-3
    )
    env.set_arm(env.goal_q)
    ok, dist = env.evaluate()
    assert ok and dist < 1e-3
    # the cube's distance decides, against the 3 cm tolerance
    for dz, want in ((0.029, True), (0.031, False)):
        env.cube_target = env.cube_position() + np.array([0.0, 0.0, dz])
        assert env.evaluate()[0] is want
    # a success ends the episode as terminated
    env.set_seed(2)
    td = env.reset()
    env.cube_target = env.cube_position().copy()
    out = env.step(td.set(keys.ACTION, torch.zeros(7)))["next"]
    assert out.get(keys.SUCCESS).item() and out.get(keys.TERMINATED).item()


def test_blocks_collide_with_their_current_size(env):
    """Resized blocks (geom_size after compiling) collide by their current extents."""
    env.set_seed(0)
    env.reset()
    cube = env.cube_position()
    n = len(env.shapes)
    for shape in (BOX, CYLINDER):
        i = env.shapes.index(shape)
        pos = np.stack([[-3.0 - j, 3.0, 0.05] for j in range(n)])
        size = np.full((n, 3), 0.01)
        hz = 0.5 * (cube[2] - env.cfg.scene.cube_half)  # top just under the cube's bottom
        for top_gap, touches in ((0.004, False), (-0.004, True)):
            size[i] = [0.03, 0.03, hz - top_gap / 2]
            pos[i] = [cube[0], cube[1], hz - top_gap / 2]
            env.place_obstacles(pos, size, np.zeros(n))
            env.set_arm(env.layout["q_start"])
            assert bool(env.robot_obstacle_contacts()) is touches, (shape, top_gap)


def test_goal_observation_and_restore():
    e = make("reach", seed=0, images=True, image_size=32)
    e.set_seed(4)
    td = e.reset()
    qpos = e.data.qpos.copy()
    g = e.goal_observation()
    torch.testing.assert_close(g.get(keys.Q), td.get(keys.GOAL_Q), atol=1e-6, rtol=0)
    assert not torch.equal(g.get(keys.RGB), td.get(keys.RGB))
    assert np.array_equal(e.data.qpos, qpos)
    e.close()


def test_pushing_into_a_block_is_bounded_and_joint_p_does_not_get_through(env):
    """The oracle P-controller drives straight at the goal: contact, bounded, no success."""
    env.set_seed(0)
    td = env.reset()
    goal, peak = td.get(keys.GOAL_Q), 0.0
    for _ in range(120):
        td.set(keys.ACTION, 2.0 * (goal - td.get(keys.Q)))
        td = env.step(td)["next"]
        peak = max(peak, td.get(keys.TACTILE).max().item() + td.get(keys.UNSENSED_FORCE).item())
    assert 0 < peak < 1000.0 and np.isfinite(env.data.qpos).all()
    assert not td.get(keys.SUCCESS).item()


def test_make_is_strict_about_options():
    with pytest.raises(TypeError, match="unknown Reach option"):
        make("reach", succes_pos=0.1)
    e = make("reach", seed=0, images=False, success_pos=0.05, max_steps=10)
    assert e.cfg.success_pos == 0.05 and e.task.max_steps == 10
    e.close()


def test_the_front_camera_looks_at_the_workspace():
    from tactic.envs.reach import FRONT_CAMERA
    from tactic.envs.scene import CameraConfig, camera_rotation

    e = make("reach", seed=0, images=True, image_size=32)
    e.reset()
    T = e.camera.extrinsic(e.data)  # OpenCV camera frame -> base
    pos, at = np.array(FRONT_CAMERA["pos"]), np.array(FRONT_CAMERA["lookat"])
    np.testing.assert_allclose(T[:3, 3], pos, atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], (at - pos) / np.linalg.norm(at - pos), atol=1e-9)
    assert T[2, 1] < 0 and abs(T[2, 0]) < 1e-9  # image down is down, image right horizontal
    e.close()
    # without lookat: straight down, image up along the base's +x (the Maze's camera)
    R = camera_rotation(CameraConfig())
    np.testing.assert_array_equal(R, np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
