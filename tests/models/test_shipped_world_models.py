"""The shipped CPU world-model and draft checkpoints load safely and agree with each other."""

from pathlib import Path

import pytest
import torch

from tactic import keys
from tactic.models import DraftWorldModel, WorldModel
from tactic.robots import load_robot
from tactic.testing.models import synthetic_batch

CKPT = Path(__file__).resolve().parents[2] / "checkpoints"


@pytest.mark.skipif(not (CKPT / "draft_cpu.ckpt").exists(), reason="no shipped checkpoints")
def test_shipped_checkpoints_load_and_share_the_full_model():
    wm = WorldModel.load(CKPT / "world_model_cpu.ckpt")
    draft = DraftWorldModel.load(CKPT / "draft_cpu.ckpt")
    n_dof = load_robot("kinova3", skin="kinova-22").n_dof  # the robot they were trained on
    assert wm.latent_dim == 384 and wm.hparams.image_size == (64, 64)
    assert wm.hparams.action_std is not None and len(wm.hparams.action_std) == n_dof
    # saved before n_dof was a hyper-parameter: it comes from the action statistics
    assert wm.hparams.n_dof == draft.full.hparams.n_dof == n_dof
    sd, sd_draft = wm.state_dict(), draft.full.state_dict()
    assert all(torch.equal(sd[k], sd_draft[k]) for k in sd)
    b = synthetic_batch(2, 11, 64)
    with torch.no_grad():
        z = wm.encode(b)
        u, u0 = b[keys.ACTION][:, 2:10], b[keys.ACTION][:, :2]
        full, fast = wm.rollout(z[:, :3], u, u0), draft.rollout(z[:, :3], u, u0)
        assert full.shape == fast.shape == (2, 8, 384)
        assert torch.isfinite(full).all() and torch.isfinite(fast).all()
        p = wm.decode_contacts(full)
        assert ((p >= 0) & (p <= 1)).all()
