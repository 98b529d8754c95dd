"""The planner on another robot: every kinematic controller builds from the Reach task's spec
(the Panda, 291 taxels) and plans a step; nothing in it is sized for the Gen3."""

import pytest
import torch

from tactic import keys
from tactic.envs import make
from tactic.planners.controller import CONTROLLERS, make_controller


@pytest.fixture(scope="module")
def env():
    e = make("reach", seed=0, images=False)
    yield e
    e.close()


def test_tactic_k_plans_a_step_on_the_panda(env):
    ctrl = make_controller("tactic-k", task=env.task)
    robot = ctrl.mppi.robot
    assert (robot.name, robot.n_dof, robot.n_taxels) == ("panda", 7, 291)
    assert ctrl.mppi.cfg.dt == env.task.control_dt
    assert ctrl.mppi.cfg.shaping.f_safe == env.task.f_safe
    env.set_seed(0)
    td = env.reset()
    ctrl.reset()
    for _ in range(3):
        ctrl(td)
        u = td.get(keys.ACTION)
        assert u.shape == (7,) and torch.isfinite(u).all()
        assert (u.abs() <= env.robot.qd_max.float() + 1e-5).all()
        td = env.step(td)["next"]
    # the plan heads for the goal: the first command moves the hand toward it
    env.set_seed(0)
    td = env.reset()
    ctrl.reset()
    d0 = td.get(keys.GOAL_DIST).item()
    for _ in range(10):
        td = env.step(ctrl(td))["next"]
    assert td.get(keys.GOAL_DIST).item() < d0


@pytest.mark.parametrize("name", ["tactic-k-noqp", "tactic-k-nocasa", "joint-p", "straight-ee"])
def test_other_controllers_on_the_panda(env, name):
    assert not CONTROLLERS[name].uses_images
    ctrl = make_controller(name, task=env.task)
    env.set_seed(1)
    td = env.reset()
    ctrl.reset()
    ctrl(td)
    u = td.get(keys.ACTION)
    assert u.shape == (7,) and torch.isfinite(u).all()


def test_a_task_spec_of_another_robot_is_refused(env):
    from tactic.robots import load_robot

    with pytest.raises(ValueError, match="does not match task 'reach'"):
        make_controller("tactic-k", task=env.task, robot=load_robot("kinova3", skin="sim"))
