"""Fixtures of the world-model tests: tiny synthetic data, a tiny trained checkpoint."""

import pytest
import torch

from tactic.testing.models import quiet_trainer, tiny_world_model


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One intra-op thread: on a small shared CPU extra threads only oversubscribe it."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def wm_data():
    from tactic.testing.models import SyntheticWindowDataModule

    return SyntheticWindowDataModule(n_train=8, n_val=4, batch_size=4, image_size=16)


@pytest.fixture(scope="session")
def wm_checkpoint(tmp_path_factory, wm_data):
    """A tiny WorldModel trained for a few steps, saved by a Trainer: (path, model)."""
    torch.manual_seed(0)
    model = tiny_world_model(wm_data)
    trainer = quiet_trainer(max_steps=3, limit_val_batches=1)
    trainer.fit(model, wm_data)
    path = tmp_path_factory.mktemp("wm") / "world_model.ckpt"
    trainer.save_checkpoint(path)
    return path, model.eval()


@pytest.fixture(scope="session")
def tiny_dinov3(tmp_path_factory):
    """A random tiny DINOv3 ViT in Hugging Face format (the real weights' format)."""
    pytest.importorskip("transformers")
    from tactic.testing.models import write_tiny_dinov3

    return write_tiny_dinov3(tmp_path_factory.mktemp("dinov3") / "dinov3-tiny")
