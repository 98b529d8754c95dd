"""Bed Bathing as a torchrl environment: specs, seeding, the wipe, the person's compliance."""

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tactic import keys
from tactic.envs import ENVS, make
from tactic.envs.bed_bathing import PERSON_PREFIX, right_arm, wipe_path


@pytest.fixture(scope="module")
def env():
    e = make("bed-bathing", seed=0, images=False)
    yield e
    e.close()


def test_registered_with_its_task_record(env):
    assert "bed-bathing" in ENVS
    task = env.task
    assert (task.name, task.checkpoints, task.skin, task.n_taxels) == (
        "bed-bathing", "bed-bathing", "sim", 168)  # fmt: skip
    assert task.goal_keys == (keys.GOAL_POS, keys.GOAL_QUAT, keys.GOAL_Q,
                              keys.GOAL_WIPE_POINTS, keys.GOAL_WIPE_DONE)  # fmt: skip
    with pytest.raises(TypeError, match="unknown Bed Bathing option"):
        make("bed-bathing", n_poles=3)


def test_specs_with_and_without_images(env):
    check_env_specs(env)
    img = make("bed-bathing", seed=1, images=True, image_size=32)
    try:
        check_env_specs(img)
        td = img.reset()
        seg = td.get(keys.SEGMENTATION)
        assert (seg == keys.ROBOT).any() and (seg == keys.OBJECT).any()  # arm; bed and person
        assert td.get(keys.RGB).shape == (32, 32, 3)
    finally:
        img.close()
    td = env.reset()
    assert td.get(keys.GOAL_WIPE_POINTS).shape == (10, 3)
    assert td.get(keys.WIPE_COVERAGE).item() == 0.0
    assert not td.get(keys.PERSON_FORCE_VIOLATION).item()
    assert td.get(keys.PERSON_FORCE_VIOLATION).dtype == torch.bool


def test_layouts_are_deterministic_per_seed(env):
    def episode(seed):
        env.set_seed(seed)
        td = env.reset()
        lay = env.layout
        gen = torch.Generator().manual_seed(1)
        qs = []
        for a in (torch.rand(10, 7, generator=gen) * 2 - 1) * 0.6:
            td.set(keys.ACTION, a)
            td = env.step(td)["next"]
            qs.append(td.get(keys.Q).clone())
        return lay["wipe_points"].copy(), lay["q_subgoals"].copy(), env.data.mocap_pos.copy(), \
            torch.stack(qs)  # fmt: skip

    a, b, c = episode(3), episode(3), episode(4)
    for x, y in zip(a[:3], b[:3], strict=True):
        assert np.array_equal(x, y)
    assert torch.equal(a[3], b[3])
    assert not np.allclose(a[0], c[0]) and not np.allclose(a[2], c[2])


def test_the_goal_is_the_active_subgoal_and_every_target_is_reachable(env):
    env.set_seed(2)
    td = env.reset()
    assert env.active == 0  # the approach over the first wipe point
    assert np.allclose(td.get(keys.GOAL_POS).numpy(), env.subgoal_pos[0], atol=1e-6)
    assert np.allclose(td.get(keys.GOAL_Q).numpy(), env.subgoal_q[0], atol=1e-6)
    lay = env.layout
    rail_top = lay["mattress_z"] + lay["rail_height"]
    face = env.subgoal_pos[0] - env.cfg.scene.handle_length * env.wipe_normals[0]
    face -= env.cfg.scene.sponge_size[2] * env.wipe_normals[0]
    assert face[2] >= rail_top + env.cfg.approach_clearance - 1e-9  # the sponge clears the rail
    for q, p, R in zip(env.subgoal_q, env.subgoal_pos, env.subgoal_rot, strict=True):
        pos, rot = env.robot.ee_pose(torch.as_tensor(q))  # the robot's own kinematics
        assert np.allclose(pos.numpy(), p, atol=2e-3) and np.allclose(rot.numpy(), R, atol=2e-3)
    # the hand's target puts the sponge's face press_depth into the skin along the normal
    reach = env.cfg.scene.handle_length + env.cfg.scene.sponge_size[2] - env.cfg.press_depth
    assert np.allclose(env.wipe_goal_pos, env.wipe_points + reach * env.wipe_normals)
    normals = env.wipe_normals
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.allclose(np.einsum("kij,kj->ki", env.wipe_goal_rot, [[0, 0, 1]] * len(normals)),
                       -normals, atol=1e-9)  # the tool axis points into the skin  # fmt: skip
    hit = env.line_contacts(env.layout["q_start"], env.subgoal_q[0])  # blocked_reach
    assert hit["bed"] or hit["tool_bed"]


def test_wipe_path_geometry_by_hand():
    ends = right_arm(0.0, 0.0)  # straight arm along -y from the shoulder at (-0.2, -0.02)
    radii = {"r_forearm": 0.037, "r_upper_arm": 0.045}
    p, n, t, seg = wipe_path(ends, radii, 4, 0.04, 0.09)
    assert seg.tolist() == [0, 0, 1, 1]
    # forearm from y = -0.57 (wrist) to -0.31 (elbow), upper arm to -0.02: arc 0.55 m
    arc = np.linspace(0.04, 0.55 - 0.09, 4)
    assert np.allclose(p[:, 1], -0.57 + arc)
    assert np.allclose(p[:, 0], -0.2) and np.allclose(t, [0, 1, 0])
    assert np.allclose(p[:, 2], [0.074, 0.074, 0.09, 0.09])  # the top of each segment
    tilt = np.radians(20)
    p2, n2, _, _ = wipe_path(ends, radii, 4, 0.04, 0.09, tilt)
    assert np.allclose(n2[0], [-np.sin(tilt), 0, np.cos(tilt)])  # toward -x, the robot's side
    axis = np.array([-0.2, p2[0, 1], 0.037])
    assert np.linalg.norm(p2[0] - axis) == pytest.approx(0.037)  # still on the surface


def _hold(env, q, steps):
    """Hold the arm at q (zero commands) for steps control steps; returns the last step."""
    env.set_arm(q)
    env.begin_episode(q, np.random.default_rng(0))
    for _ in range(steps):
        td = env.step(TensorDict({keys.ACTION: torch.zeros(7)}, []))["next"]
    return td


def test_pressing_a_wipe_point_covers_it_and_the_limb_is_a_spring(env):
    env.set_seed(5)
    env.reset()
    k = 3
    td = _hold(env, env.wipe_q[k], 40)  # 1 s: the limb settles under the sponge
    f = td.get(keys.TOOL_FORCE).item()
    assert env.cfg.f_min <= f <= env.cfg.f_safe
    assert env.covered[k] and td.get(keys.WIPE_COVERAGE).item() >= 0.1
    assert td.get(keys.GOAL_WIPE_DONE)[k].item() == 1.0
    # the tool's contact with the person is the task's: neither sensed nor unsensed
    assert td.get(keys.UNSENSED_FORCE).item() == 0.0
    assert td.get(keys.PERSON_FORCE).item() >= f - 1e-4
    # static equilibrium: the contact forces on the forearm equal its springs' push
    m, d = env.model, env.data
    geom = m.geom(PERSON_PREFIX + "r_forearm").id
    body = m.geom_bodyid[geom]
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if geom not in (c.geom1, c.geom2):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        world = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2, in the world
        total += world if c.geom2 == geom else -world
    j = [m.joint(f"{PERSON_PREFIX}r_forearm_{a}").id for a in "xyz"]
    delta = d.qpos[m.jnt_qposadr[j]]
    k_vec = m.jnt_stiffness[j]
    assert body == m.jnt_bodyid[j[0]]
    assert delta[2] < -1e-3  # the limb sank under the sponge
    anchor = d.xmat[m.body_parentid[body]].reshape(3, 3)  # slides are in the anchor's frame
    push = anchor @ (k_vec * delta)  # what holds the springs compressed: k delta
    assert np.allclose(total, push, atol=0.02 * np.linalg.norm(push) + 0.02)


def test_goal_observation_restores_the_state(env):
    env.set_seed(1)
    td = env.reset()
    q0 = env.data.qpos.copy()
    g = env.goal_observation()
    assert np.array_equal(env.data.qpos, q0)
    assert not torch.allclose(g.get(keys.Q), td.get(keys.Q))
    assert env.coverage == 0.0  # observing the goal state wipes nothing


def test_the_joint_space_planner_presses_the_person_not_the_rail(env):
    from tactic.data.rrt import CollisionChecker, RRTConfig, plan

    env.set_seed(0)
    env.reset()
    checker = CollisionChecker(env, RRTConfig(mode="contact"))
    # the sponge pressing the skin at a wipe point (a spring, within the force bound): valid
    assert checker.valid(env.wipe_q[2])
    assert not CollisionChecker(env, RRTConfig(mode="free")).valid(env.wipe_q[2])
    # somewhere on the straight motion to the approach a link or the tool is in the rail
    q0, qa = env.layout["q_start"], env.subgoal_q[0]
    assert not all(checker.valid(q0 + s * (qa - q0)) for s in np.linspace(0, 1, 40))
    res = plan(env, RRTConfig(mode="contact"), seed=0)
    assert res.success
    assert np.allclose(res.path[0], q0)
    assert np.allclose(res.path[-len(env.wipe_q) :], env.wipe_q)  # then the wipe, in order
    head = res.path[: -len(env.wipe_q)]
    assert checker.segment_valid(head[0], head[1]) or res.start_repaired
    assert all(checker.segment_valid(a, b) for a, b in zip(head[1:-1], head[2:], strict=True))
