"""A task added from outside the package: one box prop, a position goal, one registration.

This is the recipe of :mod:`tactic.envs.arm` written as a test: subclass ``ArmEnv``, fill in
the hooks, register a builder in ``ENVS``, build it with ``make``; torchrl's
``check_env_specs`` validates what the base derives from the hooks.
"""

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
import torch
from torchrl.data import Unbounded
from torchrl.envs.utils import check_env_specs

from tactic import keys
from tactic.envs import ENVS, ArmConfig, ArmEnv, TaskSpec, make

BOX = "toy_box"


@dataclass
class ToyBoxConfig(ArmConfig):
    box_pos: tuple[float, float, float] = (0.45, 0.1, 0.05)  # m, centre of the box
    box_half: float = 0.05  # m, half edge
    tolerance: float = 0.05  # m, success radius around the target


class ToyBoxEnv(ArmEnv):
    """Bring the hand 10 cm above a box lying in front of the robot."""

    task_name = "toy-box"
    cfg: ToyBoxConfig

    def add_props(self, spec: mujoco.MjSpec) -> None:
        h = self.cfg.box_half
        spec.worldbody.add_body(name=BOX, pos=list(self.cfg.box_pos)).add_geom(
            name=f"{BOX}_geom",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[h, h, h],
            rgba=[0.2, 0.4, 0.9, 1],
            contype=2,
            conaffinity=1,
        )

    def object_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        return np.array([model.geom(f"{BOX}_geom").id])

    def sample_initial_state(self, rng: np.random.Generator) -> dict:
        target = np.asarray(self.cfg.box_pos) + [0.0, 0.0, self.cfg.box_half + 0.1]
        q0 = np.asarray(self.robot.q_home) + rng.uniform(-0.05, 0.05, self.robot.n_dof)
        return {"q_start": q0, "target": target}

    def goal_spec(self) -> dict:
        return {keys.GOAL_POS: Unbounded(shape=(3,), dtype=torch.float32)}

    def goal_entries(self) -> dict:
        return {keys.GOAL_POS: self.layout.get("target", np.zeros(3))}

    def evaluate(self) -> tuple[bool, float]:
        d = float(np.linalg.norm(self.ee_pose()[0] - self.layout["target"]))
        return d <= self.cfg.tolerance, d


@pytest.fixture
def toy_task():
    @ENVS.register("toy-box", description="hand above a box (test task)")
    def make_toy_box(seed: int = 0, images: bool = False, f_safe: float = 15.0) -> ToyBoxEnv:
        return ToyBoxEnv(ToyBoxConfig(images=images, f_safe=f_safe), seed=seed)

    yield "toy-box"
    ENVS.unregister("toy-box")


def test_a_task_registered_from_outside_runs(toy_task):
    env = make(toy_task, seed=1, images=True, f_safe=12.0)
    check_env_specs(env)
    assert env.task == TaskSpec(
        name="toy-box",
        robot=env.robot.name,
        n_dof=env.robot.n_dof,
        n_taxels=env.robot.n_taxels,
        control_dt=0.025,
        f_safe=12.0,
        f_min=2.0,
        max_steps=1200,
        goal_keys=(keys.GOAL_POS,),
        skin=env.robot.layout.name,
    )
    td = env.reset()
    assert set(td.get(keys.GOAL).keys()) == {keys.GOAL_POS[1]}
    seg = td.get(keys.SEGMENTATION)
    assert (seg == keys.OBJECT).any() and (seg == keys.ROBOT).any()  # the box is the object
    q0 = td.get(keys.Q).clone()
    for _ in range(5):
        td.set(keys.ACTION, torch.full((env.robot.n_dof,), 0.2))
        td = env.step(td)["next"]
    assert not torch.allclose(td.get(keys.Q), q0)
    dist = td.get(keys.GOAL_DIST).item()
    expected = np.linalg.norm(td.get(keys.EE_POS).numpy() - env.layout["target"])
    assert dist == pytest.approx(expected, abs=1e-6)
    assert td.get(keys.REWARD).item() == pytest.approx(-dist)
    with pytest.raises(NotImplementedError, match="no goal configuration"):
        env.goal_observation()
    with pytest.raises(TypeError, match="unknown option"):
        make(toy_task, box_size=0.1)
    env.close()


def test_unregistered_task_is_gone(toy_task):
    ENVS.unregister(toy_task)
    with pytest.raises(KeyError, match="known tasks"):
        make(toy_task)
    ENVS.register(toy_task, lambda: None)  # the fixture's cleanup removes it again
