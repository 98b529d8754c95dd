"""The DINO-WM planners on Granular: registration, the hybrid cost's FK term against a hand
computation, and closed-loop steps on the real task with a tiny untrained model."""

import dataclasses

import pytest
import torch
from torch.utils.data import DataLoader

pytest.importorskip("transformers")

from tactic import keys  # noqa: E402
from tactic.planners.cem import CEMConfig  # noqa: E402
from tactic.planners.controller import CONTROLLERS, make_controller  # noqa: E402
from tactic.planners.hybrid import R_LATENT  # noqa: E402
from tactic.planners.hybrid_goal import HybridGoalConfig  # noqa: E402
from tactic.robots import load_robot  # noqa: E402
from tactic.testing.models import quiet_trainer  # noqa: E402

VARIANTS = ("dino-cem", "dino-cem-hybrid", "dino-mppi", "dino-mppi-hybrid")


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    """A tiny DinoWM (7 joints, frames 2 rows apart) after one training step, saved by Lightning."""
    from tactic.testing.models import granular_window_batch, tiny_dino_wm

    torch.manual_seed(0)
    model = tiny_dino_wm(frame_stride=2, context=2, horizon=4)
    batch = granular_window_batch(T=6, size=32)
    trainer = quiet_trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(model, DataLoader([batch], batch_size=None, collate_fn=lambda b: b))
    path = tmp_path_factory.mktemp("store") / "dino_wm_cpu.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.fixture(scope="module")
def env():
    from tactic.envs import make

    e = make("granular", seed=0, images=True, max_steps=4)
    yield e
    e.close()


def test_variants_registered_and_the_suite():
    from tactic.eval.suites import suite_runs

    assert set(VARIANTS) <= set(CONTROLLERS.names())
    assert all(CONTROLLERS[n].uses_images for n in VARIANTS)
    assert [r.label for r in suite_runs("granular-hybrid")] == [f"{n}@granular" for n in VARIANTS]


def test_hybrid_cost_adds_the_fk_term(ckpt, env):
    from tactic.models.dino_wm import DinoWM

    gcfg = HybridGoalConfig(w_latent=0.7, w_ee=2.5)
    small = CEMConfig(horizon=2, n_samples=6, top_k=3, iterations=1, n_execute=2)
    ctrl = make_controller("dino-cem-hybrid", task=env.task, world_model=ckpt, goal=gcfg,
                           cem=small)  # fmt: skip
    latent = make_controller("dino-cem", task=env.task, world_model=ckpt, goal=gcfg, cem=small)
    assert isinstance(ctrl.mppi.model.model, DinoWM) and latent.mppi.cost.cfg.w_ee == 0.0
    td = env.reset()
    rollout, cost = ctrl.mppi.model, ctrl.mppi.cost
    rollout.observe(td)
    rollout.set_goal(env.goal_observation())
    state = td.select(*ctrl.in_keys)
    u = torch.randn(5, 2, 7) * 0.2
    roll = rollout.rollout(state, u)
    total = cost(roll, state)
    # by hand: q_hat_H = q0 + frame_dt * sum_h u_h; FK through the robot; L1 latent energy
    robot = load_robot(env.task.robot).float()
    q_end = td.get(keys.Q) + rollout.frame_dt * u.sum(1)
    p = robot.ee_pose(q_end)[0]
    ee = 2.5 * (p - td.get(keys.GOAL_POS)).norm(dim=-1)
    lat = 0.7 * (roll.get(R_LATENT)[:, -1] - rollout.z_goal).abs().flatten(1).mean(-1)
    assert torch.allclose(total, lat + ee, atol=1e-5)
    assert torch.allclose(latent.mppi.cost(roll, state), lat, atol=1e-6)


@pytest.mark.parametrize("name", ["dino-cem-hybrid", "dino-mppi"])
def test_closed_loop_granular_steps(ckpt, env, name):
    from tactic.eval.runner import run_episode
    from tactic.planners.mppi import MPPIConfig

    if "cem" in name:
        small = {"cem": CEMConfig(horizon=2, n_samples=8, top_k=4, iterations=2, n_execute=2)}
    else:
        small = {"mppi": MPPIConfig(horizon=2, n_particles=8, w_smooth=0.0)}
    ctrl = make_controller(name, task=env.task, world_model=ckpt, **small)
    tr = run_episode(env, ctrl, seed=0)
    acts = torch.tensor(tr.arrays()["actions"])
    assert tr.steps == 4 and torch.isfinite(acts).all()
    robot = load_robot(env.task.robot)
    assert (acts.abs() <= robot.qd_max.float() + 1e-5).all()
    assert torch.equal(acts[0], acts[1])  # held for one frame (stride 2), then replanned
    model = ctrl.mppi.model if "cem" in name else ctrl.mppi.planner.model
    assert model.z_goal is not None


def test_missing_checkpoint_names_the_granular_group(env, monkeypatch, tmp_path):
    from tactic.checkpoints import ENV_VAR

    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    task = dataclasses.replace(env.task)
    with pytest.raises(FileNotFoundError, match="granular"):
        make_controller("dino-cem", task=task)
