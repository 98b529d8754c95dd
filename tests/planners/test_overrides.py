"""Planner settings from the command line (``--set``): parsing, nesting, building."""

import pytest

from tactic.planners.controller import make_controller
from tactic.planners.overrides import applicable, override_options, parse_overrides


def test_values_are_typed_by_their_field_and_nested_fields_reach_the_planner():
    o = parse_overrides(["mppi.shaping.sigma_null=0.4", "mppi.full_covariance=false",
                         "mppi.horizon=6", "hybrid.lambda_v=0"])  # fmt: skip
    assert o == (("hybrid.lambda_v", 0.0), ("mppi.full_covariance", False),
                 ("mppi.horizon", 6), ("mppi.shaping.sigma_null", 0.4))  # fmt: skip
    opts = override_options(o)
    assert opts["mppi"].shaping.sigma_null == 0.4 and opts["mppi"].horizon == 6
    assert opts["mppi"].shaping.sigma_force == 1.0  # the other fields keep their defaults
    kin = override_options(applicable("tactic-k", o))  # TACTIC-K takes no hybrid settings
    assert set(kin) == {"mppi"}
    ctrl = make_controller("tactic-k", self_collision=False, **kin)
    assert ctrl.mppi.cfg.horizon == 6 and ctrl.mppi.cfg.shaping.sigma_null == 0.4
    assert not ctrl.mppi.cfg.full_covariance


def test_sections_apply_to_the_controllers_that_take_them():
    o = parse_overrides(["hybrid.w_goal=3", "mppi.n_particles=20"])
    assert applicable("tactic-k", o) == (("mppi.n_particles", 20),)
    assert applicable("tactic", o) == o


@pytest.mark.parametrize(
    "item, message",
    [
        ("nope.x=1", "unknown section 'nope'"),
        ("mppi=1", "name a field"),
        ("mppi.shaping=1", "is a group of settings"),
        ("mppi.horizon.x=1", "'horizon' has no fields"),
        ("mppi.full_covariance=maybe", "expected true or false"),
        ("mppi.shaping.f_min=1", "is the task's"),
        ("hybrid.use_kinematics=false", "fixed by the controller variant"),
    ],
)
def test_bad_settings_are_refused_with_a_reason(item, message):
    with pytest.raises(ValueError, match=message):
        parse_overrides([item])
    with pytest.raises(ValueError, match="set twice"):
        parse_overrides(["mppi.horizon=4", "mppi.horizon=5"])


def test_a_tasks_tuned_settings_are_the_start_and_explicit_ones_go_on_top():
    import dataclasses

    from tactic.envs.task import TaskSpec
    from tactic.planners.controller import MAZE_GOAL_KEYS
    from tactic.planners.mppi import MPPIConfig
    from tactic.planners.overrides import merged

    tuned = parse_overrides(["mppi.n_particles=24", "mppi.horizon=6", "hybrid.w_goal=2"])
    task = TaskSpec("maze", "kinova3", 7, 22, goal_keys=MAZE_GOAL_KEYS, planner=tuned)
    ctrl = make_controller("tactic-k", task=task, self_collision=False)
    assert (ctrl.mppi.cfg.n_particles, ctrl.mppi.cfg.horizon) == (24, 6)
    # the task's control period still reaches the planner beside its tuned settings
    fast = dataclasses.replace(task, control_dt=0.05)
    assert make_controller("tactic-k", task=fast, self_collision=False).mppi.cfg.dt == 0.05
    ctrl = make_controller("tactic-k", task=task, self_collision=False, mppi=MPPIConfig())
    assert ctrl.mppi.cfg.n_particles == 100  # an explicit configuration replaces them
    top = merged(tuned, parse_overrides(["mppi.n_particles=8"]))
    assert dict(top) == {"hybrid.w_goal": 2.0, "mppi.horizon": 6, "mppi.n_particles": 8}
