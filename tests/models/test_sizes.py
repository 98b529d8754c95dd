"""Model sizes come from the robot and the data, not from module constants."""

import lightning
import pytest
import torch

from tactic import keys
from tactic.models import DraftWorldModel, WorldModel
from tactic.models.world_model import infer_sizes
from tactic.testing.models import SyntheticWindowDataModule, quiet_trainer, tiny_world_model


@pytest.fixture(scope="module")
def six_joint_data():
    """A toy robot with 6 joints and 10 taxels (not the Gen3's 7 and 22)."""
    return SyntheticWindowDataModule(n_train=4, n_val=2, batch_size=2, image_size=16, n_dof=6,
                                     n_taxels=10)  # fmt: skip


def test_a_world_model_for_another_robot_trains_and_decodes_its_sizes(six_joint_data, tmp_path):
    torch.manual_seed(0)
    m = tiny_world_model(six_joint_data)
    assert m.hparams.n_dof == 6 and m.hparams.n_taxels == 10
    trainer = quiet_trainer(max_steps=1, limit_val_batches=1)
    trainer.fit(m, six_joint_data)
    b = six_joint_data.val_td[:2]
    with torch.no_grad():
        z = m.eval().encode(b)
        zr = m.rollout(z[:, :3], b[keys.ACTION][:, 2:10])
        assert m.decode_contacts(zr).shape == (2, 8, 10) and m.decode_q(zr).shape == (2, 8, 6)
    ck = tmp_path / "six.ckpt"
    trainer.save_checkpoint(ck)
    assert WorldModel.load(ck).hparams.n_dof == 6
    draft = DraftWorldModel(teacher=str(ck), hidden=16)
    assert draft.rollout(z[:, :3], b[keys.ACTION][:, 2:10]).shape == zr.shape


def test_n_dof_is_the_length_of_the_action_statistics_unless_given():
    tiny = dict(WorldModel.TINY, image_size=16, n_taxels=22)
    assert WorldModel(**tiny, action_mean=[0.0] * 5, action_std=[1.0] * 5).hparams.n_dof == 5
    assert WorldModel(**tiny, n_dof=4).action_encoder.conv.in_channels == 4
    with pytest.raises(ValueError, match="n_dof is not known"):
        WorldModel(**tiny)
    with pytest.raises(ValueError, match="needs n_taxels"):
        WorldModel(**dict(tiny, n_taxels=None), n_dof=7)
    with pytest.raises(ValueError, match="5 entries"):  # given and statistics disagree
        WorldModel(**tiny, n_dof=5, action_mean=[0.0] * 7, action_std=[1.0] * 7)


def test_checkpoints_without_size_hyperparameters_still_load(tmp_path):
    """Checkpoints from before n_dof was a hyper-parameter (and without action statistics,
    or even without n_taxels) get their sizes from the state dict."""
    torch.manual_seed(0)
    m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=6, n_taxels=9).eval()
    ck = {"state_dict": m.state_dict(), "hyper_parameters": dict(m.hparams),
          "tactic": {"model": "WorldModel", "format": 1},
          "pytorch-lightning_version": lightning.__version__}  # fmt: skip
    for k in ("n_dof", "n_taxels", "backbone_options"):
        del ck["hyper_parameters"][k]
    assert infer_sizes(ck["hyper_parameters"], ck["state_dict"]) == {"n_dof": 6, "n_taxels": 9}
    path = tmp_path / "old.ckpt"
    torch.save(ck, path)
    back = WorldModel.load(path)
    assert back.hparams.n_dof == 6 and back.hparams.n_taxels == 9
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in m.state_dict().items())
