"""Subgoal switching in the controller (paper, "Progress Variables and Subgoals")."""

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.planners.controller import PlannerModule, SubgoalSchedule
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.robots import load_robot
from tactic.testing.fakes import RecordingLatentModel, joint_target_cost


def _obs(q0: float) -> TensorDict:
    q = torch.zeros(7)
    q[0] = q0
    return TensorDict(
        {keys.OBS: {"q": q, "qd": torch.zeros(7), "tactile": torch.zeros(22)}}, batch_size=[]
    )


def _goal(i: int) -> TensorDict:
    return TensorDict({keys.OBS: {"q": torch.full((7,), float(i))}}, batch_size=[])


def test_the_latent_goal_follows_the_predicted_progress():
    robot = load_robot("kinova3").float()
    model = RecordingLatentModel()
    mppi = MPPI(robot, model, joint_target_cost(torch.zeros(7)), MPPIConfig(n_particles=16))
    ctrl = PlannerModule(mppi)
    # progress = the first joint of the (fake) latent; subgoals at 0.1, 0.3, 0.5 rad
    sched = SubgoalSchedule(
        progress=torch.tensor([[0.1], [0.3], [0.5]]),
        observations=[_goal(0), _goal(1), _goal(2)],
        delta=0.05,
        predict=lambda z: z[:1],
    )
    ctrl.reset(subgoals=sched)
    assert model.goal is sched.observations[0]
    seen = []
    for q0 in (0.0, 0.04, 0.12, 0.2, 0.31, 0.6, 0.49):
        ctrl(_obs(q0))
        seen.append(sched.index)
    # 0.12 is within 0.05 of subgoal 0 -> 1; 0.31 of subgoal 1 -> 2; the last one stays
    assert seen == [0, 0, 1, 1, 2, 2, 2]
    assert model.goal is sched.observations[2]
    assert model.calls_by_name["set_goal"] == 3  # the start and two switches


def test_a_schedule_needs_one_observation_per_subgoal_and_a_latent_model():
    with pytest.raises(ValueError, match="one observation per subgoal"):
        SubgoalSchedule(torch.zeros(2, 1), [_goal(0)], 0.1, lambda z: z)
    from tactic.planners.controller import make_controller

    ctrl = make_controller("tactic-k", self_collision=False)
    with pytest.raises(ValueError, match="latent rollout model"):
        ctrl.reset(subgoals=SubgoalSchedule(torch.zeros(1, 1), [_goal(0)], 0.1, lambda z: z))


def test_the_shipped_value_model_drives_a_schedule():
    """With the shipped IQL value's progress heads and the hybrid model's latents."""
    from tactic.checkpoints import resolve_checkpoint
    from tactic.envs import make
    from tactic.models.value import GoalConditionedIQL
    from tactic.planners.controller import make_controller

    path = resolve_checkpoint(None, "value", required=False)
    if path is None:
        pytest.skip("no shipped value checkpoint")
    env = make("maze-v0", seed=1, images=True)
    ctrl = make_controller("tactic", task=env.task, mppi=MPPIConfig(n_particles=16))
    iql = GoalConditionedIQL.load(path, latent_dim=ctrl.mppi.model.world.latent_dim)
    td = env.reset()
    goal = env.goal_observation()
    xi_goal = iql.predict_progress(ctrl.mppi.model.world.encode(goal.unsqueeze(0))[0])
    big = 1e6  # a threshold every prediction meets: one switch per step until the last
    sched = SubgoalSchedule(
        torch.stack([xi_goal, xi_goal]), [goal, goal], big, iql.predict_progress
    )
    ctrl.reset(subgoals=sched)
    ctrl(td)
    assert sched.index == 1
    env.close()
