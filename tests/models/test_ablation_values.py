"""Each ablation world model plans with the value trained on its own latents (issue 14)."""

import pytest
import torch

import tactic.checkpoints as ck
from tactic.checkpoints import ENV_VAR, SHIPPED
from tactic.envs.task import TaskSpec
from tactic.models.value import GoalConditionedIQL
from tactic.planners.controller import CONTROLLERS, MAZE_GOAL_KEYS, VALUE_ROLES, make_controller
from tactic.testing.models import quiet_trainer, tiny_world_model


def _save_value(latent_dim: int, path) -> None:
    iql = GoalConditionedIQL(latent_dim=latent_dim, action_dim=7, hidden=8)
    ckpt = {"state_dict": iql.state_dict(), "hyper_parameters": dict(iql.hparams)}
    iql.on_save_checkpoint(ckpt)  # the format tag a Trainer writes
    torch.save(ckpt, path)


@pytest.fixture
def group_store(tmp_path, monkeypatch, wm_data):
    """A checkpoint store holding only a task group "grp" with a NoTac model and its value."""
    store = tmp_path / "store"
    (store / "grp").mkdir(parents=True)
    monkeypatch.setattr(ck, "_base_dirs", lambda: [store])
    monkeypatch.delenv(ENV_VAR, raising=False)
    torch.manual_seed(0)
    wm = tiny_world_model(wm_data, use_tactile=False)
    trainer = quiet_trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(wm, wm_data)
    trainer.save_checkpoint(store / "grp" / SHIPPED["world_model_notac"])
    return store / "grp", wm.latent_dim


def _task() -> TaskSpec:
    return TaskSpec("maze", "kinova3", 7, 22, goal_keys=MAZE_GOAL_KEYS, checkpoints="grp")


def test_an_ablation_loads_its_own_value_from_the_task_folder(group_store):
    folder, latent_dim = group_store
    small = dict(self_collision=False)
    assert make_controller("tactic-notac", task=_task(), **small).mppi.terminal is None
    _save_value(latent_dim, folder / SHIPPED[VALUE_ROLES["world_model_notac"]])
    ctrl = make_controller("tactic-notac", task=_task(), **small)
    assert ctrl.mppi.terminal is not None
    # the full model's value file (another latent size) is never used for an ablation
    (folder / SHIPPED["value_notac"]).unlink()
    _save_value(latent_dim + 3, folder / SHIPPED["value"])
    assert make_controller("tactic-notac", task=_task(), **small).mppi.terminal is None


def test_each_variant_declares_the_files_it_loads():
    roles = {n: CONTROLLERS.entry(n).meta["checkpoint_roles"] for n in CONTROLLERS.names()
             if n.startswith("tactic") and CONTROLLERS[n].uses_images}  # fmt: skip
    assert roles["tactic"] == {"world_model": ("world_model",), "draft": ("draft",),
                               "value": ("value",)}  # fmt: skip
    assert roles["tactic-novalue"] == {"world_model": ("world_model",), "draft": ("draft",)}
    assert roles["tactic-notac"] == {"world_model": ("world_model_notac",),
                                     "value": ("value_notac",)}  # fmt: skip
    assert roles["tactic-notacnomask"]["value"] == ("value_notacnomask",)
    assert all(r in SHIPPED for v in roles.values() for rs in v.values() for r in rs)
