"""Vision backbones are registered by name; a new one plugs into the world model unchanged."""

import pytest
import torch
from torch import nn

from tactic import keys
from tactic.models import WorldModel
from tactic.models.encoders import BACKBONES, DINOv3Backbone, SmallViT
from tactic.testing.models import quiet_trainer, synthetic_batch


class PooledConv(nn.Module):
    """A toy backbone defined outside the package: one strided convolution, average-pooled."""

    def __init__(self, image_size, pool="cls_mean", freeze=False, width: int = 8):
        super().__init__()
        self.image_size, self.pool = tuple(image_size), pool
        self.conv = nn.Conv2d(3, width, kernel_size=4, stride=4)
        self.out_dim = width
        if freeze:
            self.requires_grad_(False)

    def forward(self, x):
        assert tuple(x.shape[-2:]) == self.image_size  # it is told the size it will see
        return self.conv(x).mean((-2, -1))  # (N, width)


@pytest.fixture
def toy_backbone():
    BACKBONES.register("toy-conv", PooledConv, description="test backbone")
    yield "toy-conv"
    BACKBONES.unregister("toy-conv")


def test_builtin_backbones_are_registered_classes():
    assert BACKBONES.get("vit") is SmallViT and BACKBONES.get("dinov3") is DINOv3Backbone
    assert {"vit", "dinov3"} <= set(BACKBONES.names())


def test_a_backbone_registered_outside_the_package_trains_and_round_trips(
    toy_backbone, wm_data, tmp_path
):
    torch.manual_seed(0)
    st = wm_data.stats
    m = WorldModel(
        backbone=toy_backbone, backbone_options={"width": 12}, image_size=wm_data.image_size,
        n_taxels=wm_data.n_taxels, vision_dim=8, tactile_dim=8, proprio_dim=8, pred_dim=16,
        pred_depth=1, pred_heads=2, action_mean=st["action"]["mean"],
        action_std=st["action"]["std"], qd_std=st["qd"]["std"],
    )  # fmt: skip
    assert isinstance(m.encoder.backbone, PooledConv) and m.encoder.backbone.out_dim == 12
    b = synthetic_batch(2, 11, 16, seed=2)
    assert m.encode(b).shape == (2, 11, 3 * 8 + 8 + 8)
    before = m.encoder.backbone.conv.weight.detach().clone()
    trainer = quiet_trainer(max_steps=2, limit_val_batches=1)
    trainer.fit(m, wm_data)
    assert not torch.equal(before, m.encoder.backbone.conv.weight)  # the backbone trained
    ck = tmp_path / "toy.ckpt"
    trainer.save_checkpoint(ck)
    loaded = WorldModel.load(ck)
    assert loaded.hparams.backbone == toy_backbone
    assert loaded.hparams.backbone_options == {"width": 12}
    m.eval()
    with torch.no_grad():
        z = m.encode(b)
        torch.testing.assert_close(loaded.encode(b), z, rtol=0, atol=0)
        u = b[keys.ACTION][:, 2:10]
        torch.testing.assert_close(loaded.rollout(z[:, :3], u), m.rollout(z[:, :3], u))


def test_unknown_backbones_and_options_are_refused(toy_backbone):
    sizes = dict(n_dof=7, n_taxels=22, image_size=16)
    with pytest.raises(KeyError, match=r"unknown backbone 'nope'; known backbones: .*'toy-conv'"):
        WorldModel(**WorldModel.TINY, backbone="nope", **sizes)
    with pytest.raises(TypeError, match=r"got unknown option\(s\) \['widht'\]"):
        WorldModel(**WorldModel.TINY, backbone=toy_backbone, backbone_options={"widht": 3},
                   **sizes)  # fmt: skip


def test_the_vit_keys_of_existing_configs_still_size_the_vit():
    m = WorldModel(**WorldModel.TINY, n_dof=7, n_taxels=22, image_size=16)
    vit = m.encoder.backbone
    assert isinstance(vit, SmallViT) and vit.patch.kernel_size == (8, 8)
    assert vit.cls.shape[-1] == WorldModel.TINY["vit_dim"] and m.hparams.backbone_options is None
    frozen = WorldModel(**WorldModel.TINY, n_dof=7, n_taxels=22, image_size=16,
                        freeze_backbone=True)  # fmt: skip
    assert not any(p.requires_grad for p in frozen.encoder.backbone.parameters())
