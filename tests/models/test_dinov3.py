"""DINOv3 backbone: loading a Hugging Face-format folder, freezing, and checkpoint round trips."""

import shutil
import sys

import pytest
import torch

from tactic import keys
from tactic.models import WorldModel
from tactic.models.encoders import DINOV3_HF_ID, DINOv3Backbone
from tactic.testing.models import quiet_trainer, synthetic_batch


def test_missing_transformers_says_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "transformers", None)  # import fails as if not installed
    with pytest.raises(ImportError, match=r"tactic\[dinov3\]"):
        DINOv3Backbone(tmp_path)


def test_missing_weights_say_where_to_put_them(tmp_path):
    pytest.importorskip("transformers")
    where = tmp_path / "nowhere"
    with pytest.raises(FileNotFoundError) as e:
        DINOv3Backbone(where)
    assert str(where) in str(e.value) and DINOV3_HF_ID in str(e.value)


def test_dinov3_loads_the_hf_folder_and_pools_its_tokens(tiny_dinov3):
    import transformers

    ref = transformers.DINOv3ViTModel.from_pretrained(str(tiny_dinov3)).eval()
    bb = DINOv3Backbone(tiny_dinov3, freeze=True, pool="cls_mean")
    x = torch.randn(2, 3, 32, 48)
    with torch.no_grad():
        h = ref(pixel_values=x).last_hidden_state  # (2, 1 + 2 registers + 6 patches, 32)
    assert h.shape == (2, 1 + 2 + 6, 32) and bb.out_dim == 64
    torch.testing.assert_close(bb(x), torch.cat([h[:, 0], h[:, 3:].mean(1)], -1))
    assert not any(p.requires_grad for p in bb.parameters())
    assert not bb.train().model.training  # frozen: stays in eval mode
    tuned = DINOv3Backbone(tiny_dinov3, freeze=False, pool="cls")
    tuned(x).sum().backward()
    assert tuned.model.embeddings.patch_embeddings.weight.grad is not None


def test_world_model_with_dinov3_round_trips_without_the_folder(tiny_dinov3, wm_data, tmp_path):
    folder = tmp_path / "weights"
    shutil.copytree(tiny_dinov3, folder)
    st = wm_data.stats
    m = WorldModel(
        backbone="dinov3", backbone_path=str(folder), freeze_backbone=True, image_resize=32,
        image_size=wm_data.image_size, vision_dim=16, tactile_dim=16, proprio_dim=16,
        pred_dim=32, pred_depth=1, pred_heads=2,
        action_mean=st["action"]["mean"], action_std=st["action"]["std"],
        n_taxels=wm_data.n_taxels,
    )  # fmt: skip
    assert m.hparams.dinov3_config["hidden_size"] == 32
    frozen = {n for n, p in m.named_parameters() if not p.requires_grad}
    assert frozen and all(n.startswith("encoder.backbone.") for n in frozen)
    trainer = quiet_trainer(max_steps=2, limit_val_batches=1)
    trainer.fit(m, wm_data)
    ck = tmp_path / "wm_dinov3.ckpt"
    trainer.save_checkpoint(ck)
    shutil.rmtree(folder)  # the checkpoint alone must rebuild the backbone
    loaded = WorldModel.load(ck)
    m.eval()
    b = synthetic_batch(2, 11, 16, seed=1)
    with torch.no_grad():
        z = m.encode(b)
        torch.testing.assert_close(loaded.encode(b), z, rtol=0, atol=1e-6)
        u = b[keys.ACTION][:, 2:10]
        torch.testing.assert_close(
            loaded.rollout(z[:, :3], u), m.rollout(z[:, :3], u), rtol=0, atol=1e-6
        )
