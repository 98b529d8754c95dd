"""Every world-model config in configs/ trains one step through the `tactic fit` CLI."""

from pathlib import Path

import pytest
import yaml

from tactic.cli.fit import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
WORLD_MODEL_CONFIGS = [
    "maze/world_model.yaml",
    "maze/world_model_cpu.yaml",
    "maze/world_model_cpu_v1.yaml",
    "maze/world_model_notac.yaml",
    "maze/world_model_notacnomask.yaml",
    "maze/world_model_notac_v1.yaml",
    "maze/world_model_notacnomask_v1.yaml",
    "maze/draft_cpu.yaml",
    "maze/draft_cpu_v1.yaml",
    "bed_bathing/world_model_cpu_v1.yaml",
    "bed_bathing/draft_cpu_v1.yaml",
]
MODEL_CLASSES = ("tactic.models.WorldModel", "tactic.models.DraftWorldModel")


@pytest.fixture(scope="module")
def episode_dataset(tmp_path_factory):
    """A tiny synthetic dataset on disk in the collected format (16 x 16 images)."""
    from tactic.testing.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "maze", rows=(20, 15, 30, 12))


def test_every_world_model_config_is_smoke_tested():
    found = set()
    for p in CONFIGS.rglob("*.yaml"):
        model = (yaml.safe_load(p.read_text()) or {}).get("model") or {}
        if model.get("class_path") in MODEL_CLASSES:
            found.add(str(p.relative_to(CONFIGS)))
    assert found == set(WORLD_MODEL_CONFIGS)


@pytest.mark.parametrize("name", WORLD_MODEL_CONFIGS)
def test_config_runs_fast_dev_run(name, episode_dataset, wm_checkpoint, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # runs/ and logs land in the temporary folder
    extra = []
    if name == "maze/world_model.yaml":
        pytest.importorskip("transformers")
        from tactic.testing.models import write_tiny_dinov3

        extra = ["--model.init_args.backbone_path", str(write_tiny_dinov3(tmp_path / "dino"))]
    if "/draft" in name:
        extra = ["--model.init_args.teacher", str(wm_checkpoint[0])]
    argv = [
        "fit", "--config", str(CONFIGS / name), "--data.init_args.root", str(episode_dataset),
        "--data.init_args.batch_size", "2", "--trainer.fast_dev_run", "true",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        *extra,
    ]  # fmt: skip
    assert main(argv) == 0


def test_dataset_statistics_are_linked_into_the_model(episode_dataset, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cli = main(
        ["--config", str(CONFIGS / "maze/world_model_cpu.yaml"), "--data.init_args.root",
         str(episode_dataset), "--data.init_args.horizon", "5"],
        run=False,
    )  # fmt: skip
    stats, hp = cli.datamodule.stats, cli.model.hparams
    assert hp.action_mean == pytest.approx(stats["action"]["mean"].tolist())
    assert hp.action_std == pytest.approx(stats["action"]["std"].tolist())
    assert hp.qd_std == pytest.approx(stats["qd"]["std"].tolist())
    assert hp.image_size == (16, 16) and hp.horizon == 5 and hp.context == 3
    assert cli.model.action_encoder.mean.tolist() == pytest.approx(hp.action_mean)
    # sizes come from the dataset's robot, not from module constants
    assert hp.n_dof == cli.datamodule.n_dof and hp.n_taxels == cli.datamodule.n_taxels


def test_wandb_overlay_parses(episode_dataset, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("WANDB_MODE", "offline")
    cli = main(
        ["--config", str(CONFIGS / "maze/world_model_cpu.yaml"), "--config",
         str(CONFIGS / "maze/wandb.yaml"), "--data.init_args.root", str(episode_dataset)],
        run=False,
    )  # fmt: skip
    names = [type(lg).__name__ for lg in cli.trainer.loggers]
    assert names == ["CSVLogger", "WandbLogger"]


def _train_one_epoch(config: str, root, tmp_path, *extra: str) -> Path:
    argv = [
        "fit", "--config", str(CONFIGS / config), "--data.init_args.root", str(root),
        "--data.init_args.batch_size", "2", "--trainer.max_epochs", "1",
        "--trainer.limit_train_batches", "2", "--trainer.limit_val_batches", "1",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        *extra,
    ]  # fmt: skip
    assert main(argv) == 0
    (last,) = tmp_path.glob(f"runs/{Path(config).stem}/version_*/checkpoints/last.ckpt")
    return last


def test_cli_checkpoints_load_safely_and_reproduce(episode_dataset, tmp_path, monkeypatch):
    import torch

    from tactic import keys
    from tactic.models import DraftWorldModel, WorldModel
    from tactic.testing.models import synthetic_batch

    monkeypatch.chdir(tmp_path)
    wm_path = _train_one_epoch("maze/world_model_cpu.yaml", episode_dataset, tmp_path)
    ckpt = torch.load(wm_path, weights_only=True)  # safe deserialisation of the whole file
    assert ckpt["hyper_parameters"]["action_mean"] is not None
    wm = WorldModel.load(wm_path)
    assert wm.hparams.image_size == (16, 16) and wm.latent_dim == 384
    draft_path = _train_one_epoch(
        "maze/draft_cpu.yaml", episode_dataset, tmp_path, "--model.init_args.teacher", str(wm_path)
    )
    wm_path.unlink()  # the draft checkpoint carries the full model
    draft = DraftWorldModel.load(draft_path)
    assert draft.full.hparams.pred_dim == 128
    b = synthetic_batch(2, 11, 16)
    with torch.no_grad():
        z = wm.encode(b)
        torch.testing.assert_close(draft.encode(b), z, rtol=0, atol=1e-6)
        u = b[keys.ACTION][:, 2:10]
        torch.testing.assert_close(
            draft.full.rollout(z[:, :3], u), wm.rollout(z[:, :3], u), rtol=0, atol=1e-6
        )
        assert draft.rollout(z[:, :3], u).shape == (2, 8, 384)
    metrics = (draft_path.parents[1] / "metrics.csv").read_text().splitlines()[0]
    assert "val/one_step_err" in metrics
    wm_metrics = (tmp_path / "runs/world_model_cpu").glob("version_*/metrics.csv")
    header = next(iter(wm_metrics)).read_text().splitlines()[0]
    names = ("val/latent_mse_h8", "val/contact_f1_h1", "val/contact_auroc", "val/joint_err_h1",
             "val/latent_var_epoch", "val/contact_f1_best", "val/latent_rel_mse_h8")  # fmt: skip
    for name in names:
        assert name in header
