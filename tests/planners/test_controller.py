"""Controllers by name: strict options, the task's limits, checkpoints, input checks."""

import logging

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.checkpoints import resolve_checkpoint
from tactic.envs.task import TaskSpec
from tactic.planners.controller import CONTROLLERS, PlannerModule, make_controller
from tactic.planners.mppi import MPPIConfig

NAMES = [
    "tactic",
    "tactic-l",
    "tactic-nocasa",
    "tactic-noqp",
    "tactic-notac",
    "tactic-notacnomask",
    "tactic-novalue",
    "tactic-k",
    "tactic-k-noqp",
    "tactic-k-nocasa",
]
SMALL = MPPIConfig(n_particles=8)


def _ckpt(role):
    return resolve_checkpoint(None, role, required=False)


learned = pytest.mark.skipif(
    any(_ckpt(r) is None for r in ("world_model", "draft", "world_model_notac")),
    reason="shipped world model, draft or ablation checkpoints missing",
)


def _obs(**over):
    td = TensorDict(
        {
            keys.Q: torch.tensor([0.0, 0.6, 3.1, -1.1, 0.0, -1.0, 1.6]),
            keys.QD: torch.zeros(7),
            keys.TACTILE: torch.zeros(22),
            keys.GOAL_POS: torch.tensor([0.4, 0.0, 0.4]),
            keys.GOAL_QUAT: torch.tensor([1.0, 0.0, 0.0, 0.0]),
        },
        [],
    )
    for k, v in over.items():
        td.set(getattr(keys, k), v)
    return td


# ------------------------------------------------------------------ registry
def test_all_controllers_registered_with_metadata():
    names = set(CONTROLLERS.names())
    assert {*NAMES, "joint-p", "straight-ee"} <= names
    for name in sorted(names):  # the baselines too: every controller says what it is
        assert CONTROLLERS[name].description, name
    baselines = {"diffusion-policy", "tdmpc2", "tdmpc2-cpu", "dreamerv3"}
    assert baselines <= names
    for name in NAMES:
        info = CONTROLLERS[name]
        assert info.description and info.uses_images == (not name.startswith("tactic-k"))
        assert CONTROLLERS.entry(name).meta["uses_images"] == info.uses_images


@pytest.mark.parametrize(
    "name, options, match",
    [
        ("tactic-k", {"worldmodel": "x.ckpt"}, "worldmodel"),
        ("tactic-k", {"bogus": 1}, "bogus"),
        ("tactic-k", {"world_model": "x.ckpt"}, "world_model"),  # not used by TACTIC-K
        ("tactic-k", {"use_qp": False}, "use_qp"),  # the variant's identity is fixed
        ("tactic-novalue", {"value": "v.ckpt"}, "value"),
        ("tactic-notac", {"draft": "d.ckpt"}, "draft"),
        ("tactic", {"dtype": torch.float64}, "dtype"),
    ],
)
def test_unknown_or_unused_options_are_refused(name, options, match):
    with pytest.raises(TypeError, match=match) as err:
        make_controller(name, **options)
    assert "it accepts" in str(err.value)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(KeyError, match="tactic-k-nocasa"):
        make_controller("tactic-x")


# ------------------------------------------------------------------ the task
def test_task_limits_reach_shaping_costs_and_rate():
    task = TaskSpec(
        "maze", "kinova3", 7, 22, control_dt=0.05, f_safe=10.0, f_min=1.5, goal_keys=(keys.GOAL_Q,)
    )
    ctrl = make_controller("tactic-k", task=task, self_collision=False)
    sh = ctrl.mppi.cfg.shaping
    assert (sh.f_safe, sh.f_min) == (10.0, 1.5)
    assert (ctrl.mppi.cost.cfg.f_safe, ctrl.mppi.cost.cfg.f_min) == (10.0, 1.5)
    assert ctrl.mppi.cfg.dt == 0.05 and ctrl.mppi.model.dt == 0.05
    assert ctrl.mppi.model.f_min == 1.5
    assert keys.GOAL_Q in ctrl.in_keys and keys.GOAL_POS not in ctrl.in_keys
    # a given cost configuration keeps its weights but takes the task's limits
    from tactic.planners.costs import KinematicCostConfig

    ctrl = make_controller("tactic-k", task=task, cost=KinematicCostConfig(w_u=3.0))
    assert ctrl.mppi.cost.cfg.w_u == 3.0 and ctrl.mppi.cost.cfg.f_safe == 10.0


def test_without_a_task_the_maze_defaults_and_given_configs_hold():
    ctrl = make_controller("tactic-k", mppi=MPPIConfig(dt=0.04), self_collision=False)
    assert ctrl.mppi.cfg.dt == 0.04 and ctrl.mppi.cfg.shaping.f_safe == 15.0
    assert ctrl.in_keys == [keys.Q, keys.QD, keys.TACTILE, keys.GOAL_POS, keys.GOAL_QUAT]


def test_env_task_builds_a_controller():
    from tactic.envs import make

    env = make("maze", images=False, max_steps=2, f_safe=10.0)
    ctrl = make_controller("tactic-k", task=env.task, mppi=SMALL)
    assert ctrl.mppi.cfg.shaping.f_safe == 10.0 == ctrl.mppi.cost.cfg.f_safe
    ctrl.reset()
    td = env.rollout(2, policy=ctrl, break_when_any_done=False)
    assert torch.isfinite(td.get(keys.ACTION)).all()


def test_task_robot_mismatch_is_refused():
    with pytest.raises(ValueError, match="30 taxels"):
        make_controller("tactic-k", task=TaskSpec("maze", "kinova3", 7, 30))


# ------------------------------------------------------------------ self-collision
def test_self_collision_option(tmp_path):
    assert make_controller("tactic-k", self_collision=False).mppi.cost.self_collision is None
    assert make_controller("tactic-k").mppi.cost.self_collision is not None
    from tactic.models.self_collision import save_self_collision
    from tactic.planners.collision import SelfCollisionConfig, SelfCollisionNet

    net = SelfCollisionNet(SelfCollisionConfig(hidden=8, layers=1)).eval()
    path = tmp_path / "sc.pt"
    save_self_collision(net, path, "kinova3", tuple(f"j{i}" for i in range(7)), {}, {})
    ctrl = make_controller("tactic-k", self_collision=str(path))
    q = torch.zeros(3, 7)
    torch.testing.assert_close(ctrl.mppi.cost.self_collision(q), torch.relu(0.02 - net(q)))
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        make_controller("tactic-k", self_collision=tmp_path / "missing.pt")


# ------------------------------------------------------------------ inputs
@pytest.mark.parametrize("n", [10, 30])
def test_tactile_of_the_wrong_length_is_refused(n):
    ctrl = make_controller("tactic-k", mppi=SMALL, self_collision=False)
    ctrl.reset()
    with pytest.raises(ValueError, match=r"22 taxels: expected shape \(22,\)"):
        ctrl(_obs(TACTILE=torch.zeros(n)))


@pytest.mark.parametrize(
    "key, value, name",
    [
        ("QD", torch.tensor([0.0, float("nan"), 0, 0, 0, 0, 0]), "observation/qd"),
        ("GOAL_POS", torch.tensor([float("inf"), 0.0, 0.4]), "goal/ee_pos"),
        ("DEPTH", torch.full((4, 4), float("nan")), "observation/depth"),
        ("PROXIMITY", torch.full((4, 4), float("nan")), "observation/proximity"),
        ("Q", torch.full((7,), float("nan")), "observation/q"),
    ],
)
def test_non_finite_inputs_are_named(key, value, name):
    ctrl = make_controller("tactic-k", mppi=SMALL, self_collision=False)
    ctrl.reset()
    with pytest.raises(ValueError, match=f"input {name} contains NaN"):
        ctrl(_obs(**{key: value}))
    # the planner is untouched: a good observation still plans
    assert torch.isfinite(ctrl(_obs()).get(keys.ACTION)).all()


def test_finite_inputs_pass_with_images():
    ctrl = make_controller("tactic-k", mppi=SMALL, self_collision=False)
    ctrl.reset()
    td = _obs(DEPTH=torch.ones(4, 4), PROXIMITY=torch.zeros(4, 4))
    td.set(keys.RGB, torch.zeros(4, 4, 3, dtype=torch.uint8))  # integers are not checked
    assert isinstance(ctrl, PlannerModule) and ctrl(td).get(keys.ACTION).shape == (7,)


# ------------------------------------------------------------------ world models
@pytest.fixture(scope="module")
def other_world_model(tmp_path_factory):
    """A copy of the shipped world model with one weight changed: "the user's own"."""
    ckpt = torch.load(_ckpt("world_model"), map_location="cpu", weights_only=True)
    sd = ckpt["state_dict"]
    name = next(k for k, v in sd.items() if v.is_floating_point() and v.numel() > 1)
    sd[name] = sd[name] + 0.01
    path = tmp_path_factory.mktemp("wm") / "mine.ckpt"
    torch.save(ckpt, path)
    return path, name


@learned
def test_shipped_defaults_use_the_draft_and_its_model():
    from tactic.models import WorldModel
    from tactic.planners.controller import same_weights

    model = make_controller("tactic", mppi=SMALL).mppi.model
    assert model.draft is not None and model.world is model.draft.full
    assert same_weights(model.world, WorldModel.load(_ckpt("world_model")))


@learned
def test_the_named_world_model_runs(other_world_model, caplog):
    path, name = other_world_model
    mine = torch.load(path, map_location="cpu", weights_only=True)["state_dict"][name]
    for variant in ("tactic", "tactic-l", "tactic-nocasa", "tactic-noqp", "tactic-novalue"):
        with caplog.at_level(logging.WARNING, logger="tactic.planners.controller"):
            model = make_controller(variant, world_model=path, mppi=SMALL).mppi.model
        assert torch.equal(model.world.state_dict()[name], mine), variant
        assert model.draft is None  # the shipped draft was distilled from another model
        assert "ignoring the shipped draft" in caplog.text
        caplog.clear()
    model = make_controller("tactic", world_model=path, draft=False, mppi=SMALL).mppi.model
    assert model.draft is None and not caplog.text


@learned
def test_a_draft_of_another_world_model_is_refused(other_world_model):
    path, _ = other_world_model
    with pytest.raises(ValueError, match="distilled from another world model"):
        make_controller("tactic", world_model=path, draft=_ckpt("draft"))


@learned
def test_ablations_refuse_models_with_the_ablated_inputs():
    with pytest.raises(ValueError, match="tactile on"):
        make_controller("tactic-notac", world_model=_ckpt("world_model"))
    with pytest.raises(ValueError, match="tactile on"):
        make_controller("tactic-notacnomask", world_model=_ckpt("world_model"))
    with pytest.raises(ValueError, match="tactile off"):
        make_controller("tactic", world_model=_ckpt("world_model_notac"))
    if _ckpt("world_model_notacnomask") is not None:
        with pytest.raises(ValueError, match="mask off"):
            make_controller("tactic-notac", world_model=_ckpt("world_model_notacnomask"))
    ctrl = make_controller("tactic-notac", mppi=SMALL)  # the shipped ablation model fits
    assert not ctrl.mppi.model.world.hparams.use_tactile
