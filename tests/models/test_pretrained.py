"""save_pretrained / from_pretrained round trips of every model class (tiny models)."""

from __future__ import annotations

import json

import pytest
import torch

pytest.importorskip("safetensors")

from tactic.models.draft import DraftWorldModel  # noqa: E402
from tactic.models.value import GoalConditionedIQL  # noqa: E402
from tactic.planners.collision import SelfCollisionConfig, SelfCollisionNet  # noqa: E402
from tactic.pretrained import CARD_NAME, CONFIG_NAME, WEIGHTS_NAME  # noqa: E402
from tactic.testing.models import SyntheticWindowDataModule, tiny_world_model  # noqa: E402


@pytest.fixture(scope="module")
def dm():
    return SyntheticWindowDataModule(n_train=4, n_val=2, batch_size=2, context=2, horizon=2)


def _perturbed(model: torch.nn.Module) -> torch.nn.Module:
    """Weights that differ from a fresh initialisation, so a load that did nothing fails."""
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.1)
    return model.eval()


def _same_state(a: torch.nn.Module, b: torch.nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def _models(dm):
    torch.manual_seed(0)
    wm = _perturbed(tiny_world_model(dm))
    draft = DraftWorldModel(teacher_hparams=dict(wm.hparams), hidden=16)
    draft.full.load_state_dict(wm.state_dict())
    return {
        "world_model": wm,
        "draft": _perturbed(draft),
        "value": _perturbed(GoalConditionedIQL(latent_dim=12, action_dim=7, hidden=8)),
        "self_collision": _perturbed(SelfCollisionNet(SelfCollisionConfig(hidden=8, layers=2))),
    }


@pytest.mark.parametrize("name", ["world_model", "draft", "value", "self_collision"])
def test_round_trip(dm, tmp_path, name):
    model = _models(dm)[name]
    d = model.save_pretrained(tmp_path / name, card="Trained on nothing (a test).")
    assert {p.name for p in d.iterdir()} == {CONFIG_NAME, WEIGHTS_NAME, CARD_NAME}
    meta = json.loads((d / CONFIG_NAME).read_text())
    assert meta["class"].endswith(type(model).__name__) and meta["format"] == 1
    card = (d / CARD_NAME).read_text()
    n_params = sum(p.numel() for p in model.parameters())
    assert f"parameters: {n_params:,}" in card and "a test" in card
    back = type(model).from_pretrained(d)
    assert not back.training
    _same_state(model, back)
    # same outputs as well as the same tensors
    if name == "self_collision":
        q = torch.randn(5, 7)
        torch.testing.assert_close(back(q), model(q), rtol=0, atol=0)
    elif name == "value":
        z, zg = torch.randn(3, 12), torch.randn(3, 12)
        torch.testing.assert_close(back.value(z, zg), model.value(z, zg), rtol=0, atol=0)
    else:
        wm, wb = (model, back) if name == "world_model" else (model.full, back.full)
        obs = dm.val_td[:1, 0]
        torch.testing.assert_close(wb.encode(obs), wm.encode(obs), rtol=0, atol=0)


def test_wrong_class_and_missing_files(dm, tmp_path):
    net = SelfCollisionNet()
    d = net.save_pretrained(tmp_path / "sc")
    with pytest.raises(ValueError, match="not a tactic.models.value.GoalConditionedIQL"):
        GoalConditionedIQL.from_pretrained(d)
    with pytest.raises(FileNotFoundError, match="config.json"):
        SelfCollisionNet.from_pretrained(tmp_path)
    (d / CONFIG_NAME).write_text(
        json.dumps({**json.loads((d / CONFIG_NAME).read_text()), "config": {"hidden": 9}})
    )
    with pytest.raises(ValueError, match="do not fit"):
        SelfCollisionNet.from_pretrained(d)
