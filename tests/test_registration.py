"""Extending the package from outside it: one registration each, then strict lookup.

Tasks, backbones and data drivers have their own tests (tests/envs/test_task_registration.py,
tests/models/test_backbones.py, tests/data/test_collect.py); these cover robots, controllers,
suites and presets, and the registry's strictness.
"""

import pytest
import torch
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.registry import Registry


def test_registry_is_strict():
    reg = Registry("thing")
    reg.register("a", lambda x=1: x)
    with pytest.raises(KeyError, match=r"known things: \['a'\]"):
        reg.make("b")
    with pytest.raises(TypeError, match="unknown option"):
        reg.make("a", y=2)
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a", lambda: 0)
    reg.register("a", lambda: 3, replace=True)
    assert reg.make("a") == 3
    reg.unregister("a")
    assert "a" not in reg


def test_a_robot_registered_from_outside():
    from tactic.robots import ROBOTS, load_robot
    from tactic.robots.robot import build_kinova3

    @ROBOTS.register("gen3-slow", description="a Gen3 at half its speed limits")
    def build(skin: str | None = None):  # load_robot passes the skin name
        robot = build_kinova3(skin)
        robot.qd_max.mul_(0.5)
        return robot

    try:
        r = load_robot("gen3-slow")
        assert r.n_dof == 7 and float(r.qd_max[0]) == pytest.approx(0.695)
        with pytest.raises(KeyError, match="gen3-slow"):
            load_robot("gen3-fast")
    finally:
        ROBOTS.unregister("gen3-slow")


class _Hold(TensorDictModuleBase):
    """A controller that holds still (zero joint velocity)."""

    in_keys, out_keys = [keys.Q], [keys.ACTION]
    needs_goal_observation = False

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def reset(self, goal_observation=None) -> None:
        pass

    def forward(self, td):
        td.set(keys.ACTION, torch.zeros(self.n))
        return td


def test_a_controller_and_a_suite_registered_from_outside(tmp_path):
    from tactic.cli import main
    from tactic.eval.suites import SUITES, SuiteTable
    from tactic.planners.controller import CONTROLLERS
    from tactic.planners.interfaces import Controller

    @CONTROLLERS.register("hold", description="hold still", uses_images=False)
    def build(task=None):
        return _Hold(task.n_dof if task is not None else 7)

    @SUITES.register("hold-vs-p", description="two trivial controllers")
    def tables():
        return [SuiteTable("Trivial controllers", ("hold", "joint-p"))]

    try:
        assert isinstance(CONTROLLERS.make("hold"), Controller)
        out = tmp_path / "run"
        args = ["eval", "--suite", "hold-vs-p", "--episodes", "1", "--max-steps", "3"]
        assert main([*args, "--out", str(out)]) == 0
        report = (out / "report.md").read_text()
        assert "| hold | 1 |" in report and "| joint-p | 1 |" in report
    finally:
        CONTROLLERS.unregister("hold")
        SUITES.unregister("hold-vs-p")


def test_a_preset_registered_from_outside():
    import functools

    from tactic.data.presets import PRESETS, CollectConfig, preset

    PRESETS.register("two", functools.partial(CollectConfig, n_expert=2, n_random=0))
    try:
        cfg = preset("two", image_size=32)
        assert (cfg.n_expert, cfg.n_random, cfg.image_size) == (2, 0, 32)
        with pytest.raises(KeyError, match="known presets"):
            preset("three")
    finally:
        PRESETS.unregister("two")


def test_every_suite_names_registered_controllers_and_tasks():
    from tactic.envs import ENVS
    from tactic.eval.suites import SUITES, suite_runs
    from tactic.planners.controller import CONTROLLERS

    for name in SUITES:
        runs = suite_runs(name, base_task="maze")
        assert runs, name
        for r in runs:
            assert r.controller in CONTROLLERS, (name, r)
            assert r.task in ENVS, (name, r)
    reach = suite_runs("reach-hybrid", base_task="maze")
    assert {r.task for r in reach} == {"reach"}
    assert [r.label for r in reach][:2] == ["vjepa-cem@reach", "vjepa-cem-hybrid@reach"]
