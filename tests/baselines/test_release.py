"""Slim baseline checkpoints, found per task, act as the full ones; cards come from the run."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tactic import keys
from tactic.baselines.release import BASELINES, last_validation, model_card, slim_baseline
from tactic.checkpoints import ENV_VAR, SHIPPED

ROOT = Path(__file__).resolve().parents[2]
SLIM_KEYS = {"state_dict", "hyper_parameters", "epoch", "global_step"}


def _tiny(role: str, task):
    """A tiny untrained model of ``role`` sized for ``task`` (64 px images)."""
    from tactic.robots import load_robot

    qd_max = load_robot(task.robot, skin=task.skin).qd_max.tolist()
    torch.manual_seed(0)
    if role == "tdmpc2":
        from tactic.baselines.tdmpc2 import TDMPC2

        return TDMPC2(n_taxels=task.n_taxels, image_size=(64, 64), qd_max=qd_max, latent_dim=16,
                      enc_dim=32, mlp_dim=32, num_bins=11, tactile_dim=8, proprio_dim=8,
                      image_channels=8)  # fmt: skip
    if role == "dreamerv3":
        from tactic.baselines.dreamerv3 import DreamerV3

        return DreamerV3(n_taxels=task.n_taxels, image_size=(64, 64), qd_max=qd_max, deter=32,
                         hidden=16, stoch=4, classes=4, blocks=4, units=16, layers=1,
                         num_bins=31, tactile_dim=8, proprio_dim=8, image_channels=8,
                         dec_depth=2, imag_horizon=3, horizon=4)  # fmt: skip
    from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy

    n = task.n_dof
    one = {"mean": [0.0] * n, "std": [1.0] * n, "min": [-0.5] * n, "max": [0.5] * n}
    ee = {"mean": [0.0] * 3, "std": [1.0] * 3, "min": [-1.0] * 3, "max": [1.0] * 3}
    policy = DiffusionPolicy(n_taxels=task.n_taxels, n_dof=n, image_size=(64, 64),
                             pred_horizon=8, action_horizon=4, down_dims=(8, 16), step_dim=8,
                             groups=4, image_channels=(4, 8), image_dim=8, tactile_dim=4,
                             taxel_channels=2,
                             stats={"action": one, "q": one, "qd": one, "ee_pos": ee})  # fmt: skip
    with torch.no_grad():  # EMA weights unlike the online ones: the slim file keeps the EMA
        for p in policy.ema.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return policy


def _full_checkpoint(model, path: Path) -> Path:
    """A Lightning training checkpoint (optimizer and loop state included)."""
    import lightning.pytorch as pl

    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, max_epochs=0)  # fmt: skip
    trainer.strategy.connect(model)
    trainer.save_checkpoint(path)
    return path


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Only a temporary store with a `maze/` subfolder is searched."""
    import tactic.checkpoints as ck

    monkeypatch.setattr(ck, "_base_dirs", lambda: [tmp_path / "shipped"])
    monkeypatch.delenv(ENV_VAR, raising=False)
    (tmp_path / "shipped" / "maze").mkdir(parents=True)
    return tmp_path / "shipped"


@pytest.mark.parametrize("role", ["tdmpc2", "dreamerv3", "diffusion_policy"])
def test_slim_checkpoint_in_the_task_folder_gives_the_full_ones_actions(role, store, tmp_path):
    from tactic.envs import make
    from tactic.planners.controller import make_controller

    b = BASELINES[role]
    env = make("maze", seed=0)  # 64 px images, the 168-pad skin; group "maze"
    task = env.task
    with pytest.raises(FileNotFoundError, match="train_baselines_v1.sh"):
        make_controller(b.controller, task=task)
    model = _tiny(role, task).eval()
    full = _full_checkpoint(model, tmp_path / "full.ckpt")
    slim = slim_baseline(full, store / "maze" / SHIPPED[role])
    kept = set(torch.load(slim, weights_only=True))
    assert kept <= SLIM_KEYS | {"tactic", "hparams_name", "pytorch-lightning_version"}
    assert "optimizer_states" not in kept and "loops" not in kept
    assert slim.stat().st_size < full.stat().st_size or role != "diffusion_policy"
    # TD-MPC2 with a small planning budget, the same for both
    plan = dict(num_samples=16, num_elites=4, num_pi_trajs=2, iterations=1)
    plan = plan if role == "tdmpc2" else {}
    found = make_controller(b.controller, task=task, **plan)  # resolved in <store>/maze/
    ref = make_controller(b.controller, task=task, **{role: str(full)}, **plan)
    td = env.reset()
    found.reset()
    ref.reset()
    limit = env.robot.qd_max
    for _ in range(3):
        u = found(td.clone()).get(keys.ACTION)
        torch.testing.assert_close(u, ref(td.clone()).get(keys.ACTION), rtol=0, atol=0)
        assert torch.isfinite(u).all() and (u.abs() <= limit + 1e-6).all()
        td.set(keys.ACTION, u)
        td = env.step(td)["next"]
    env.close()


def test_last_validation_takes_the_last_row_with_held_out_metrics(tmp_path):
    path = tmp_path / "metrics.csv"
    rows = [
        {"epoch": 0, "step": 9, "train/loss": 2.0, "val/loss": ""},
        {"epoch": 0, "step": 19, "train/loss": "", "val/loss": 1.5},
        {"epoch": 1, "step": 29, "train/loss": 1.0, "val/loss": ""},
        {"epoch": 1, "step": 39, "train/loss": "", "val/loss": 1.25},
        {"epoch": 2, "step": 49, "train/loss": 0.5, "val/loss": ""},
    ]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    assert last_validation(path) == {"val/loss": 1.25, "epoch": 1.0, "step": 39.0}
    with open(path, "w", newline="") as f:
        f.write("epoch,step,train/loss\n0,9,2.0\n")
    assert last_validation(path) is None


def _index_counts(root: Path, kinds: set[str]) -> dict[str, tuple[int, int]]:
    """(episodes, rows) per kind straight from the dataset's index.json."""
    out: dict[str, tuple[int, int]] = {}
    for e in json.loads((root / "index.json").read_text())["episodes"]:
        if e["kind"] in kinds:
            n, r = out.get(e["kind"], (0, 0))
            out[e["kind"]] = (n + 1, r + e["rows"])
    return out


def test_card_of_a_real_tiny_diffusion_policy_run(tmp_path, monkeypatch):
    """`tactic fit` of two batches on a tiny dataset, then slim checkpoint and card."""
    from tactic.cli.fit import main
    from tactic.testing.data import make_synthetic_dataset

    data = make_synthetic_dataset(tmp_path / "ds", rows=(20, 15, 30, 12), image_size=16)
    monkeypatch.chdir(tmp_path)
    logger = json.dumps(
        {
            "class_path": "lightning.pytorch.loggers.CSVLogger",
            "init_args": {"save_dir": "runs", "name": "diffusion_policy_v1"},
        }
    )
    argv = ["fit", "--config", str(ROOT / BASELINES["diffusion_policy"].config),
            "--data.init_args.root", str(data), "--data.init_args.batch_size", "4",
            "--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2",
            "--trainer.check_val_every_n_epoch", "1", "--trainer.logger", logger,
            "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
            "--model.init_args.down_dims", "[8,16]", "--model.init_args.step_dim", "8",
            "--model.init_args.groups", "4", "--model.init_args.image_channels", "[4,8]",
            "--model.init_args.image_dim", "8"]  # fmt: skip
    assert main(argv) == 0
    run = tmp_path / "runs" / "diffusion_policy_v1" / "version_0"
    ckpt = slim_baseline(run / "checkpoints" / "last.ckpt", tmp_path / "maze" / "dp.ckpt")
    card = model_card(run, ckpt, command="tactic fit ...", wall_s=12.0, budget="35 min")
    # every number comes from the run, the checkpoint or the dataset
    from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy

    policy = DiffusionPolicy.load(ckpt)
    n_trained = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    assert f"{n_trained:,} trained parameters" in card
    saved = torch.load(ckpt, weights_only=True)
    assert saved["global_step"] == 2 and "after 2 training batches" in card
    val = last_validation(run / "metrics.csv")
    for k in ("val/loss", "val/action_rmse", "val/action_nmse"):
        assert f"| `{k}` | {val[k]:.4g} |" in card
    # behaviour cloning: the expert episodes only, split as the DataModule splits them
    from tactic.baselines.diffusion_policy.data import DiffusionPolicyDataModule

    dm = DiffusionPolicyDataModule(str(data), pred_horizon=32, batch_size=4)
    rows = dm.store.rows
    n_exp, r_exp = _index_counts(data, {"expert"})["expert"]
    tr = (len(dm.train_episodes), sum(rows[i] for i in dm.train_episodes))
    va = (len(dm.val_episodes), sum(rows[i] for i in dm.val_episodes))
    assert tr[0] + va[0] == n_exp and tr[1] + va[1] == r_exp
    assert f"| expert | {tr[0]} | {tr[1]:,} | {va[0]} | {va[1]:,} |" in card
    assert "| random |" not in card and "task `synthetic`" in card
    assert "12 s" in card and "budget 35 min" in card and "tactic fit ..." in card
    assert "`down_dims` | `[8, 16]`" in card and "`n_dof` (from the data) | `7`" in card


@pytest.mark.slow
def test_train_baselines_script_end_to_end_and_resumable(tmp_path):
    """scripts/train_baselines_v1.sh on a tiny dataset with tiny models (minutes on 2 cores)."""
    from tactic.testing.data import make_synthetic_dataset

    data = make_synthetic_dataset(tmp_path / "ds", rows=(12, 9, 10, 8), image_size=48)
    quiet = "--trainer.enable_progress_bar false --trainer.enable_model_summary false"
    env = {
        **os.environ, "PYTHON": sys.executable, "OMP_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "BASELINE_BUDGET_MIN": "5",
        "BASELINE_VAL_EVERY_TDMPC2": "4", "BASELINE_VAL_BATCHES_TDMPC2": "1",
        "BASELINE_VAL_EVERY_DREAMERV3": "4", "BASELINE_VAL_BATCHES_DREAMERV3": "1",
        "TDMPC2_ARGS": "--model.init_args.mlp_dim 32 --model.init_args.enc_dim 32 "
                       "--model.init_args.latent_dim 16 --data.init_args.batch_size 2 "
                       f"--trainer.max_steps 20 {quiet}",
        "DREAMERV3_ARGS": "--model.init_args.deter 32 --model.init_args.units 16 "
                          "--model.init_args.hidden 16 --model.init_args.imag_horizon 3 "
                          "--data.init_args.horizon 4 --data.init_args.stride 1 "
                          "--data.init_args.val_stride 1 --data.init_args.batch_size 2 "
                          f"--trainer.max_steps 10 {quiet}",
        "DIFFUSION_POLICY_ARGS": "--model.init_args.down_dims [8,16] --model.init_args.step_dim "
                                 "8 --model.init_args.groups 4 --data.init_args.batch_size 4 "
                                 f"--trainer.max_epochs 1 {quiet}",
    }  # fmt: skip
    script = str(ROOT / "scripts" / "train_baselines_v1.sh")
    out = tmp_path / "ck"
    subprocess.run(["bash", script, str(data), str(out)], cwd=tmp_path, env=env, check=True)
    for role, b in BASELINES.items():
        ckpt = out / SHIPPED[role]
        card = (out / SHIPPED[role].replace(".ckpt", ".md")).read_text()
        assert card.startswith(f"# ck/{ckpt.name} — {b.title}")
        assert "## Held-out episodes (last validation)" in card and "| `val/loss` |" in card
        assert "max_time 00:00:05:00" in card and f"{role}_v1" in card
        from tactic.baselines.release import load_baseline

        assert not load_baseline(ckpt).training
    # resumable: every finished checkpoint is kept, nothing is retrained
    again = subprocess.run(["bash", script, str(data), str(out)], cwd=tmp_path, env=env,
                           check=True, capture_output=True, text=True)  # fmt: skip
    assert again.stdout.count("skipped") == 3
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "diffusion_policy_v1", "dreamerv3_v1", "tdmpc2_v1"]  # fmt: skip
