"""The declared interfaces, each driven through its caller with a minimal fake."""

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.planners.controller import PlannerModule, make_controller
from tactic.planners.interfaces import Controller, LatentRolloutModel, RolloutModel
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout
from tactic.robots import load_robot
from tactic.testing.fakes import (
    JointIntegrator,
    JointPController,
    RecordingLatentModel,
    joint_target_cost,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot("kinova3").float()


def _state(q):
    return TensorDict({keys.Q: q, keys.QD: torch.zeros(7), keys.TACTILE: torch.zeros(22)}, [])


def test_protocol_membership(robot):
    assert isinstance(KinematicRollout(robot), RolloutModel)
    assert not isinstance(KinematicRollout(robot), LatentRolloutModel)
    assert isinstance(JointIntegrator(), RolloutModel)
    assert isinstance(RecordingLatentModel(), LatentRolloutModel)
    assert isinstance(make_controller("tactic-k", self_collision=False), Controller)
    policy = JointPController(torch.zeros(7))
    assert isinstance(policy, Controller) and not isinstance(policy, PlannerModule)
    assert not isinstance(object(), Controller)


def test_mppi_plans_with_a_fake_rollout_model(robot):
    """MPPI needs only ``rollout``: the fake integrator reaches a joint target."""
    torch.manual_seed(0)
    target = torch.tensor([0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1])
    model = JointIntegrator(dt=0.05)
    # a lookahead of 0.8 s; no cross-replan smoothing, whose scale is set for the Maze costs
    cfg = MPPIConfig(n_particles=64, horizon=16, dt=0.05, w_smooth=0.0)
    mppi = MPPI(robot, model, joint_target_cost(target), cfg)
    q = torch.zeros(7)
    d0 = float((q - target).norm())
    for _ in range(40):
        q = q + model.dt * mppi.step(_state(q))[0]
    assert model.calls == 40
    assert float((q - target).norm()) < 0.1 * d0


def test_a_fake_controller_drives_a_maze_episode():
    """A Controller that is no planner runs in a torchrl rollout of the Maze env."""
    from tactic.envs import make

    env = make("maze", images=False, max_steps=8)
    start = env.reset()
    q0 = start.get(keys.Q)
    policy = JointPController(q0 + 0.2, gain=2.0, qd_max=env.robot.qd_max.float())
    policy.reset(env.goal_observation() if policy.needs_goal_observation else None)
    td = env.rollout(
        8, policy=policy, break_when_any_done=False, auto_reset=False, tensordict=start
    )
    assert td.batch_size == (8,) and policy.resets == 1
    a = td.get(keys.ACTION)
    assert torch.isfinite(a).all() and (a[0] > 0).all()  # moves toward q0 + 0.2
    # the joints moved toward the target
    assert float((td.get(keys.nxt(keys.Q))[-1] - (q0 + 0.2)).norm()) < float(
        (0.2 * torch.ones(7)).norm()
    )


def test_planner_module_calls_the_latent_interface(robot):
    model = RecordingLatentModel()
    target = torch.full((7,), 0.1)
    module = PlannerModule(MPPI(robot, model, joint_target_cost(target), MPPIConfig(n_particles=8)))
    assert module.needs_goal_observation
    goal = TensorDict({keys.Q: target}, []).select(keys.Q)
    module.reset(goal)
    assert model.calls_by_name == {"observe": 0, "set_goal": 1, "reset": 1, "rescore": 0}
    assert model.goal is goal
    for _ in range(3):
        module(_state(torch.zeros(7)))
    assert model.calls_by_name == {"observe": 3, "set_goal": 1, "reset": 1, "rescore": 3}
    # the executed action follows each observation into the context
    assert model.last_actions[0] is None and model.last_actions[1] is not None
    assert set(model.observed[0].keys()) == {keys.OBS}
    module.reset()  # no goal observation: the goal is cleared, not set
    assert model.calls_by_name["reset"] == 2 and model.calls_by_name["set_goal"] == 1


def test_a_kinematic_model_gets_no_latent_calls(robot):
    """The planner module only calls the latent methods on a LatentRolloutModel."""
    module = make_controller("tactic-k", mppi=MPPIConfig(n_particles=8), self_collision=False)
    assert not module.needs_goal_observation
    module.reset(TensorDict({}, []))  # a goal observation is ignored, not an error
    module(_state(torch.zeros(7)))
