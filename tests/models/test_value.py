"""IQL value: the expectile loss, target updates, the terminal term's sign, and learning."""

import lightning.pytorch as pl
import pytest
import torch
from torch.utils.data import DataLoader, TensorDataset

from tactic.models.value import (
    GoalConditionedIQL,
    advance_subgoal,
    expectile_loss,
    goal_features,
    value_terminal_cost,
)


def test_expectile_loss_known_values():
    diff = torch.tensor([2.0, -1.0])
    # tau * 4 and (1 - tau) * 1, averaged
    assert expectile_loss(diff, 0.7).item() == pytest.approx((0.7 * 4 + 0.3 * 1) / 2)
    assert expectile_loss(diff, 0.5).item() == pytest.approx(0.5 * (4 + 1) / 2)


def test_goal_features():
    z, zg = torch.ones(2, 3), torch.zeros(3)
    x = goal_features(z, zg)
    assert x.shape == (2, 9) and torch.equal(x[:, 6:], -z)


def test_target_polyak_update():
    m = GoalConditionedIQL(latent_dim=4, hidden=8)
    with torch.no_grad():
        for p in m.v.parameters():
            p.fill_(1.0)
        for p in m.v_target.parameters():
            p.fill_(0.0)
    m.update_target()
    assert all(torch.allclose(p, torch.full_like(p, 0.005)) for p in m.v_target.parameters())


def test_terminal_term_sign():
    m = GoalConditionedIQL(latent_dim=4, hidden=8)
    with torch.no_grad():
        m.v[-1].bias.fill_(5.0)
        m.v[-1].weight.zero_()
    cost = value_terminal_cost(m, lambda_v=0.1)(torch.zeros(3, 4), torch.zeros(4))
    # higher value -> lower cost
    assert torch.allclose(cost, torch.full((3,), -0.5))


def test_subgoal_switching():
    sub = torch.tensor([[0.0], [1.0], [2.0]])
    assert advance_subgoal(torch.tensor([0.05]), sub, 0, 0.1) == 1
    assert advance_subgoal(torch.tensor([0.5]), sub, 1, 0.1) == 1
    assert advance_subgoal(torch.tensor([2.0]), sub, 2, 0.1) == 2  # last subgoal stays


def test_progress_heads_learn_xi_and_drive_subgoal_switching():
    """The progress head predicts xi from z (trained with the actor), and its prediction is
    what switches subgoals at test time."""
    torch.manual_seed(0)
    batch = _chain_data()
    batch["progress"] = batch["z"].abs()  # xi = |z|, distance to the goal at 0
    m = GoalConditionedIQL(latent_dim=1, hidden=32, dropout=0.0, progress_dim=1, lr=3e-3)
    opts = m.configure_optimizers()
    for _ in range(300):
        out = m.losses(batch)
        losses = (out["loss_q"], out["loss_v"], out["loss_pi"] + out["loss_progress"])
        for opt, loss in zip(opts, losses, strict=True):
            opt.zero_grad()
            loss.backward()
            opt.step()
    m.eval()
    with torch.no_grad():
        xi = m.predict_progress(torch.tensor([[0.8], [-0.05]]))
    torch.testing.assert_close(xi, torch.tensor([[0.8], [0.05]]), atol=0.1, rtol=0)
    subgoals = torch.tensor([[0.0], [0.0]])
    assert advance_subgoal(xi[0], subgoals, 0, 0.1) == 0  # far: stay
    assert advance_subgoal(xi[1], subgoals, 0, 0.1) == 1  # reached: next subgoal
    with pytest.raises(ValueError, match="no progress heads"):
        GoalConditionedIQL(latent_dim=1, hidden=8).predict_progress(torch.zeros(1, 1))


def test_shipped_value_checkpoint_predicts_progress():
    from tactic.checkpoints import resolve_checkpoint

    path = resolve_checkpoint(None, "value", required=False)
    if path is None:
        pytest.skip("no shipped value checkpoint")
    m = GoalConditionedIQL.load(path, latent_dim=384)  # strict state dict: keys unchanged
    z = torch.randn(4, 384)
    with torch.no_grad():
        assert m.predict_progress(z).shape == (4, 5) and m.value(z, z[:1]).shape == (4,)


def _chain_data(n=256):
    z = torch.rand(n, 1) * 2 - 1
    step = -0.1 * torch.sign(z)
    zn = z + step
    return {
        "z": z,
        "action": step.repeat(1, 7),
        "z_next": zn,
        "z_goal": torch.zeros(n, 1),
        "reward": -zn.abs()[:, 0],
        "done": (zn.abs() < 0.1).float()[:, 0],
    }


def test_learns_distance_to_goal_on_a_chain():
    """States on a line, goal at 0, reward -|z|: V must increase toward the goal."""
    torch.manual_seed(0)
    batch = _chain_data()
    m = GoalConditionedIQL(latent_dim=1, hidden=32, dropout=0.0, gamma=0.9, polyak=0.05, lr=3e-3)
    opts = m.configure_optimizers()
    for _ in range(300):  # the same updates as training_step, without a Trainer
        out = m.losses(batch)
        for opt, key in zip(opts, ("loss_q", "loss_v", "loss_pi"), strict=True):
            opt.zero_grad()
            out[key].backward()
            opt.step()
        m.update_target()
    m.eval()
    probe = torch.tensor([[0.9], [0.5], [0.15]])
    v = m.value(probe, torch.zeros(1)).detach()
    assert v[0] < v[1] < v[2]


def test_lightning_training_step_runs(tmp_path):
    batch = _chain_data(64)
    keys = list(batch)
    ds = TensorDataset(*batch.values())
    loader = DataLoader(
        ds,
        batch_size=32,
        collate_fn=lambda b: {
            k: torch.stack(v) for k, v in zip(keys, zip(*b, strict=True), strict=True)
        },
    )
    m = GoalConditionedIQL(latent_dim=1, hidden=8)
    before = [p.clone() for p in m.v_target.parameters()]
    pl.Trainer(
        fast_dev_run=True,
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    ).fit(m, loader, loader)
    assert any(not torch.equal(a, b) for a, b in zip(before, m.v_target.parameters(), strict=True))


def test_checkpoint_format_and_latent_size_are_checked(tmp_path):
    m = GoalConditionedIQL(latent_dim=4, hidden=8)
    ck = {
        "state_dict": m.state_dict(),
        "hyper_parameters": dict(m.hparams),
        "tactic_value_format": 1,
    }
    torch.save(ck, tmp_path / "v.ckpt")
    back = GoalConditionedIQL.load(tmp_path / "v.ckpt", latent_dim=4)
    z = torch.randn(3, 4)
    assert torch.allclose(back.value(z, z), m.eval().value(z, z))
    with pytest.raises(ValueError, match="latents of size 4"):
        GoalConditionedIQL.load(tmp_path / "v.ckpt", latent_dim=8)
    ck["tactic_value_format"] = 0
    torch.save(ck, tmp_path / "old.ckpt")
    with pytest.raises(ValueError, match="format"):
        GoalConditionedIQL.load(tmp_path / "old.ckpt")
