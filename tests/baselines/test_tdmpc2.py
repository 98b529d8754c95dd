"""The offline plumbing (rewards, sequences, packing) and the TD-MPC2 baseline."""

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.baselines.offline import (
    ObservationLayout,
    OfflineObservationEncoder,
    RewardConfig,
    SequenceDataModule,
    transition_rewards,
)
from tactic.baselines.tdmpc2 import PACKED, TDMPC2
from tactic.data.schema import EPISODE, PROGRESS, STEP
from tactic.data.storage import EpisodeStore

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TINY = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_bins=11, tactile_dim=8, proprio_dim=8,
            image_channels=8)  # fmt: skip
TINY_PLAN = dict(num_samples=32, num_elites=4, num_pi_trajs=4, iterations=2)
QD_MAX = [1.39, 1.39, 1.39, 1.39, 1.22, 1.22, 1.22]


def test_transition_rewards_match_a_hand_computation():
    # three rows: far, closer and touching hard, at the goal
    progress = torch.tensor(
        [[0.40, 0, 0, 0, 1.0], [0.20, 0, 0, 0, 0.5], [0.01, 0, 0, 0, 0.1]]
    )  # (T=3, 5): distance m, ..., angle rad
    success = torch.tensor([[False], [False], [True]])
    tactile = torch.tensor([[0.0, 3.0], [16.0, 2.0], [15.0, 0.0]])  # N; F_safe = 15 (not >)
    cfg = RewardConfig(w_dist=2.0, w_rot=0.5, success_bonus=7.0, w_force=3.0, f_safe=15.0)
    r, term = transition_rewards(progress, success, tactile, cfg)
    # row 0 -> 1: -2 * 0.2 - 0.5 * 0.5 - 3 (16 N > 15 N); row 1 -> 2: -2 * 0.01 - 0.5 * 0.1 + 7
    expected = torch.tensor([[-0.4 - 0.25 - 3.0], [-0.02 - 0.05 + 7.0]])
    torch.testing.assert_close(r, expected)
    assert term.tolist() == [[False], [True]]
    # batched over leading dimensions
    rb, tb = transition_rewards(progress.expand(2, 3, 5), success.expand(2, 3, 1),
                                tactile.expand(2, 3, 2), cfg)  # fmt: skip
    assert rb.shape == (2, 2, 1) and tb.shape == (2, 2, 1)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A synthetic dataset with 40 px images (the smallest TD-MPC2's CNN accepts is 39)."""
    from tactic.testing.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "maze", rows=(12, 9, 10, 8),
                                  image_size=40)  # fmt: skip


def test_sequence_batches_hold_h_plus_1_rows_with_relabelled_rewards(dataset):
    dm = SequenceDataModule(str(dataset), horizon=3, batch_size=5, val_fraction=0.0)
    batch = next(iter(dm.train_dataloader()))
    assert batch.batch_size == (5, 4)
    shapes = {
        keys.Q: (7,), keys.QD: (7,), keys.TACTILE: (22,), keys.RGB: (40, 40, 3),
        keys.DEPTH: (40, 40), keys.PROXIMITY: (40, 40), keys.GOAL_POS: (3,),
        keys.GOAL_QUAT: (4,), keys.ACTION: (7,), keys.REWARD: (1,), keys.TERMINATED: (1,),
    }  # fmt: skip
    for k, s in shapes.items():
        assert batch.get(k).shape == (5, 4, *s), k
    assert batch.get(keys.REWARD).dtype == torch.float32
    assert batch.get(keys.TERMINATED).dtype == torch.bool
    # rewards of each sequence equal those of its episode's rows, recomputed here
    store = EpisodeStore(dataset)
    cfg = dm.reward
    assert cfg.f_safe == 15.0  # from the dataset's metadata
    for b in range(5):
        ep, t0 = int(batch.get(EPISODE)[b, 0]), int(batch.get(STEP)[b, 0])
        rows = store[ep][t0 : t0 + 4]
        f = rows.get(keys.TACTILE)
        d, th = rows.get(PROGRESS)[:, 0], rows.get(PROGRESS)[:, 4]
        s = rows.get(keys.SUCCESS)[:, 0].float()
        hand = (-cfg.w_dist * d - cfg.w_rot * th + cfg.success_bonus * s
                - cfg.w_force * (f.amax(-1) > cfg.f_safe).float())[1:]  # fmt: skip
        torch.testing.assert_close(batch.get(keys.REWARD)[b, :3, 0], hand)
        assert batch.get(keys.REWARD)[b, 3, 0] == 0  # no transition leaves the last row
    assert dm.qd_max == pytest.approx(QD_MAX)


def test_packing_round_trips_and_the_encoder_sees_every_modality():
    layout = ObservationLayout(7, 22, (40, 40))
    g = torch.Generator().manual_seed(0)
    td = TensorDict({k: torch.rand(2, 3, *s, generator=g) for k, s in layout.entries}, [2, 3])
    x = layout.pack(td)
    assert x.shape == (2, 3, layout.dim)
    for k, _ in layout.entries:
        torch.testing.assert_close(layout.unpack(x)[k], td.get(k))
    enc = OfflineObservationEncoder(layout, image_channels=8, tactile_dim=8, proprio_dim=8).eval()
    f = enc(x)
    assert f.shape == (2, 3, enc.out_dim)
    for k in (keys.RGB, keys.TACTILE, keys.Q, keys.GOAL_POS):  # each input changes the output
        td2 = td.clone()
        td2.set(k, td2.get(k) + 1.0)
        assert not torch.allclose(enc(layout.pack(td2)), f), k


def _tiny_model(**kw) -> TDMPC2:
    return TDMPC2(n_taxels=22, image_size=None, qd_max=QD_MAX, **{**TINY, **kw})


def _synthetic_sequences(b: int = 16, h: int = 3) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    layout = ObservationLayout(7, 22, None)
    td = TensorDict({k: torch.randn(b, h + 1, *s, generator=g) for k, s in layout.entries},
                    [b, h + 1])  # fmt: skip
    td.set(keys.ACTION, torch.rand(b, h + 1, 7, generator=g) * 2 - 1)
    td.set(keys.REWARD, -td.get(keys.EE_POS).norm(dim=-1, keepdim=True))
    td.set(keys.TERMINATED, torch.zeros(b, h + 1, 1, dtype=torch.bool))
    return td


def test_model_loss_decreases_on_a_tiny_batch():
    torch.manual_seed(0)
    m = _tiny_model(lr=3e-3)  # ten times the paper's rate: a few steps must show it
    batch = _synthetic_sequences()
    sample = m.sample(batch)
    assert sample.batch_size == (16, 3) and sample.get(("next", PACKED)).shape[:2] == (16, 3)
    model_opt, pi_opt = m.configure_optimizers()
    first = None
    for _ in range(25):
        loss, meta = m.losses(batch)
        model_opt.zero_grad()
        loss.backward()
        model_opt.step()
        pi_loss, _ = m.loss.actor_loss_from_latents(meta.get("actor_latents"))
        pi_opt.zero_grad()
        pi_loss.backward()
        pi_opt.step()
        m.q_ensemble.soft_update_target(0.01)
        first = first or {k: meta.get(k).item() for k in ("loss_reward", "loss_value")}
        first.setdefault("total", loss.item())
    assert loss.item() < 0.5 * first["total"], (first, loss.item())
    for k in ("loss_reward", "loss_value"):  # the two-hot heads learn, not only consistency
        assert meta.get(k).item() < first[k], (k, first[k], meta.get(k).item())


def _obs(n_taxels: int = 22) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    layout = ObservationLayout(7, n_taxels, None)
    return TensorDict({k: torch.randn(*s, generator=g) for k, s in layout.entries}, [])


def test_planner_is_seeded_bounded_and_warm_started():
    torch.manual_seed(0)
    m = _tiny_model().eval()
    a, b = m.controller(seed=3, **TINY_PLAN), m.controller(seed=3, **TINY_PLAN)
    c = m.controller(seed=4, **TINY_PLAN)
    ua, ub, uc = [], [], []
    for _ in range(3):
        ua.append(a(_obs()).get(keys.ACTION))
        torch.rand(5)  # the caller's RNG use does not change the plan
        ub.append(b(_obs()).get(keys.ACTION))
        uc.append(c(_obs()).get(keys.ACTION))
    ua, ub, uc = torch.stack(ua), torch.stack(ub), torch.stack(uc)
    assert ua.shape == (3, 7) and ua.dtype == torch.float32
    torch.testing.assert_close(ua, ub, rtol=0, atol=0)
    assert not torch.equal(ua, uc)
    assert (ua.abs() <= torch.tensor(QD_MAX) + 1e-6).all()
    a.reset()  # a new episode repeats the first one
    torch.testing.assert_close(a(_obs()).get(keys.ACTION), ua[0], rtol=0, atol=0)
    # the original settings are what the model plans with unless overridden
    p = m.planner()
    assert (p.horizon, p.num_samples, p.num_elites, p.iterations, p.num_pi_trajs) == (
        3, 512, 64, 6, 24,
    )  # fmt: skip


def test_controller_round_trip_on_the_maze(tmp_path, monkeypatch):
    import lightning.pytorch as pl

    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller

    env = make("maze", seed=0)  # images on: 64 px, the 168-pad skin
    task = env.task
    monkeypatch.setenv("TACTIC_CHECKPOINTS", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="none.ckpt not found"):
        make_controller("tdmpc2", task=task, tdmpc2=str(tmp_path / "none.ckpt"))
    with pytest.raises(FileNotFoundError, match="tdmpc2.yaml"):  # says how to train one
        make_controller("tdmpc2", task=task)
    assert CONTROLLERS["tdmpc2"].uses_images
    torch.manual_seed(0)
    m = TDMPC2(n_taxels=task.n_taxels, image_size=(64, 64), qd_max=QD_MAX, **TINY)
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, max_epochs=0)  # fmt: skip
    trainer.strategy.connect(m)
    path = tmp_path / "tdmpc2_maze.ckpt"
    trainer.save_checkpoint(path, weights_only=True)
    ctrl = make_controller("tdmpc2", task=task, **TINY_PLAN)  # found via $TACTIC_CHECKPOINTS
    ref = m.controller(seed=0, **TINY_PLAN)
    td = env.reset()
    ctrl.reset()
    ref.reset()
    limit = torch.tensor(QD_MAX)
    for _ in range(3):
        u = ctrl(td).get(keys.ACTION)
        torch.testing.assert_close(u, ref(td.clone()).get(keys.ACTION), rtol=0, atol=0)
        assert u.shape == (7,) and torch.isfinite(u).all() and (u.abs() <= limit + 1e-6).all()
        td = env.step(td)["next"]
    env.close()
    # a checkpoint for another skin is refused with a message naming both
    env22 = make("maze-v0", seed=0, images=False)
    with pytest.raises(ValueError, match="taxels"):
        make_controller("tdmpc2", task=env22.task, tdmpc2=str(path))
    env22.close()


def test_config_trains_through_tactic_fit(dataset, tmp_path, monkeypatch):
    from tactic.cli.fit import main

    monkeypatch.chdir(tmp_path)
    argv = [
        "fit", "--config", str(CONFIGS / "maze/tdmpc2.yaml"), "--data.init_args.root",
        str(dataset), "--data.init_args.batch_size", "2", "--trainer.fast_dev_run", "true",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        "--model.init_args.mlp_dim", "32", "--model.init_args.enc_dim", "32",
        "--model.init_args.latent_dim", "16",
    ]  # fmt: skip
    assert main(argv) == 0
    cli = main(["--config", str(CONFIGS / "maze/tdmpc2.yaml"), "--data.init_args.root",
                str(dataset)], run=False)  # fmt: skip
    hp = cli.model.hparams
    assert hp.image_size == (40, 40) and hp.n_taxels == 22 and hp.horizon == 3
    assert hp.qd_max == pytest.approx(QD_MAX)
