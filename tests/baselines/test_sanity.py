"""The sanity controllers: their math against references, and that they reach free goals."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from tactic import keys
from tactic.baselines.sanity import JointP, StraightEE, orientation_error
from tactic.envs import make
from tactic.planners.controller import CONTROLLERS, make_controller
from tactic.planners.interfaces import Controller


def test_orientation_error_is_sin_angle_times_axis():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = Rotation.random(random_state=rng)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.05, 2.5)
        R_goal = Rotation.from_rotvec(angle * axis) * R  # rotation in the world frame
        e = orientation_error(
            torch.as_tensor(R.as_matrix()), torch.as_tensor(R_goal.as_matrix())
        ).numpy()
        np.testing.assert_allclose(e, np.sin(angle) * axis, atol=1e-12)


def test_joint_p_scales_uniformly_into_the_limits():
    limit = torch.tensor([1.0, 1.0, 0.5])
    ctrl = JointP(limit)
    td = _td(q=torch.zeros(3), q_goal=torch.tensor([2.0, -1.0, 0.2]))
    u = ctrl(td).get(keys.ACTION)
    np.testing.assert_allclose(u.numpy(), [1.0, -0.5, 0.1], atol=1e-7)  # direction kept


def _td(q, q_goal):
    from tensordict import TensorDict

    return TensorDict({keys.Q: q, keys.GOAL_Q: q_goal}, batch_size=[])


@pytest.mark.parametrize("name", ["joint-p", "straight-ee"])
def test_sanity_controllers_reach_a_goal_with_no_poles(name):
    """Without obstacles both are competent: their failures on a task are the task's doing."""
    env = make("maze", seed=3, images=False, pole_rows=(), n_blockers=0)
    ctrl = make_controller(name, task=env.task)
    assert isinstance(ctrl, Controller) and not CONTROLLERS[name].uses_images
    td = env.reset()
    ctrl.reset()
    for _ in range(400):
        td = env.step(ctrl(td))["next"]
        if td.get(keys.SUCCESS).item():
            break
    assert td.get(keys.SUCCESS).item(), env.goal_error()
    env.close()


def test_straight_ee_moves_the_hand_along_the_line_to_the_goal():
    env = make("maze", seed=4, images=False, pole_rows=(), n_blockers=0)
    ctrl = StraightEE(env.robot)
    td = env.reset()
    p0, goal = env.ee_pose()[0], env.goal_pos
    line = (goal - p0) / np.linalg.norm(goal - p0)
    off = []
    for _ in range(40):
        td = env.step(ctrl(td))["next"]
        d = env.ee_pose()[0] - p0
        off.append(np.linalg.norm(d - (d @ line) * line))
    assert max(off) < 0.03  # m: within 3 cm of the straight line early in the motion
    env.close()
