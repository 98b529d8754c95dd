"""The robot description: registry, and the simulation constants the scene takes from it."""

import mujoco
import numpy as np
import pytest

from tactic.envs.scene import SceneConfig, build_arm_spec, index_arm
from tactic.robots import DEFAULT_ROBOT, ROBOTS, load_robot


def test_registry_lists_known_robots():
    assert DEFAULT_ROBOT in ROBOTS
    assert load_robot().name == DEFAULT_ROBOT
    known = r"unknown robot 'ur5'; known robots: \['kinova3', 'panda'\]"
    with pytest.raises(KeyError, match=known):
        load_robot("ur5")


def test_scene_takes_armature_and_gravity_compensation_from_the_robot(robot):
    model = build_arm_spec(robot, SceneConfig(taxel_sites=False)).compile()
    ix = index_arm(model, robot)
    np.testing.assert_array_equal(model.dof_armature[ix.robot_dof], robot.armature)
    assert robot.gravcomp and np.all(model.body_gravcomp[ix.robot_bodies[1:]] == 1.0)
    assert (ix.taxel_sites == -1).all()  # no sites asked for
    # the actuators, in joint order, drive the arm's joints
    jids = [model.joint(n).id for n in robot.joint_names]
    assert model.actuator_trnid[ix.actuators, 0].tolist() == jids
    assert model.body(ix.ee_body).name == robot.ee_link
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "overhead") == ix.camera


def test_per_joint_constants_have_one_entry_per_joint(robot):
    n = robot.n_dof
    for name in ("armature", "kp", "kd", "q_home"):
        assert len(getattr(robot, name)) == n, name
    lo, hi = robot.q_min.numpy(), robot.q_max.numpy()
    assert np.all((lo <= robot.q_home) & (robot.q_home <= hi))
