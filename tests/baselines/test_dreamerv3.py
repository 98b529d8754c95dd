"""The offline DreamerV3 baseline: RSSM, symlog / two-hot, losses, imagination, controller."""

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.baselines.dreamerv3 import BELIEF, STATE, VEC_RECO, DreamerV3
from tactic.baselines.offline import ObservationLayout

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TINY = dict(deter=32, hidden=16, stoch=4, classes=4, blocks=4, units=16, layers=1, num_bins=31,
            tactile_dim=8, proprio_dim=8, image_channels=8, dec_depth=2, imag_horizon=3,
            horizon=4)  # fmt: skip
QD_MAX = [1.39, 1.39, 1.39, 1.39, 1.22, 1.22, 1.22]


def _tiny_model(**kw) -> DreamerV3:
    return DreamerV3(n_taxels=22, image_size=None, qd_max=QD_MAX, **{**TINY, **kw})


def _synthetic_sequences(b: int = 8, h: int = 4) -> TensorDict:
    """(b, h + 1) sequences whose reward is a function of the next row (as relabelled)."""
    g = torch.Generator().manual_seed(0)
    layout = ObservationLayout(7, 22, None)
    td = TensorDict({k: torch.randn(b, h + 1, *s, generator=g) for k, s in layout.entries},
                    [b, h + 1])  # fmt: skip
    td.set(keys.ACTION, torch.rand(b, h + 1, 7, generator=g) * 2 - 1)
    d = -td.get(keys.EE_POS).norm(dim=-1, keepdim=True)  # (b, h + 1, 1)
    td.set(keys.REWARD, torch.cat([d[:, 1:], torch.zeros(b, 1, 1)], dim=1))
    td.set(keys.TERMINATED, torch.zeros(b, h + 1, 1, dtype=torch.bool))
    return td


def test_rssm_rollout_shapes_and_one_hot_latents():
    torch.manual_seed(0)
    m = _tiny_model()
    sample = m.sample(_synthetic_sequences())
    assert sample.batch_size == (8, 4)
    assert sample.get("is_init")[:, 0].all() and not sample.get("is_init")[:, 1:].any()
    out = m.loss.model_loss.world_model(sample.clone())
    nxt = out.get("next")
    assert nxt.get(STATE).shape == (8, 4, 16) and nxt.get(BELIEF).shape == (8, 4, 32)
    assert nxt.get("prior_logits").shape == (8, 4, 4, 4)
    assert nxt.get("posterior_logits").shape == (8, 4, 4, 4)
    z = nxt.get(STATE).reshape(8, 4, 4, 4)  # straight-through one-hot samples per categorical
    torch.testing.assert_close(z.sum(-1), torch.ones(8, 4, 4))
    assert set(z.unique().tolist()) <= {0.0, 1.0}
    assert nxt.get(VEC_RECO).shape == (8, 4, m.n_vec) and m.n_vec == 7 + 7 + 22 + 3 + 4 + 3 + 4
    assert nxt.get("reward_logits").shape == (8, 4, 31)
    # step t > 0 starts from step t - 1's posterior (the rollout chains the states)
    torch.testing.assert_close(out.get(STATE)[:, 1:], nxt.get(STATE)[:, :-1])
    torch.testing.assert_close(out.get(BELIEF)[:, 0], torch.zeros(8, 32))


def test_symlog_and_two_hot_round_trip_against_a_direct_computation():
    from torchrl.modules import SymExpTwoHot
    from torchrl.objectives.dreamer_v3 import symexp, symlog

    x = torch.tensor([-300.0, -9.45, -1.0, -0.1, 0.0, 0.02, 1.0, 10.0, 450.0])
    direct = torch.sign(x) * torch.log(1 + x.abs())
    torch.testing.assert_close(symlog(x), direct)
    torch.testing.assert_close(symexp(symlog(x)), x)
    th = SymExpTwoHot(255)
    # the support: symexp of 255 evenly spaced symlog values in [-20, 20]
    grid = torch.linspace(-20, 20, 255)
    torch.testing.assert_close(th.bins, torch.sign(grid) * (torch.exp(grid.abs()) - 1))
    enc = th.encode(x)  # (9, 255): two adjacent bins, weights summing to one
    assert ((enc > 0).sum(-1) <= 2).all()
    torch.testing.assert_close(enc.sum(-1), torch.ones(9))
    torch.testing.assert_close(enc @ th.bins, x, rtol=1e-5, atol=1e-5)
    for i, xi in enumerate(x.tolist()):  # interpolation weights by hand
        k = int((th.bins <= xi).sum()) - 1
        lo, hi = th.bins[k].item(), th.bins[k + 1].item()
        w_hi = (xi - lo) / (hi - lo)
        assert enc[i, k].item() == pytest.approx(1 - w_hi, abs=1e-5)
        assert enc[i, k + 1].item() == pytest.approx(w_hi, abs=1e-5)
    # decoding logits is the softmax expectation over the support
    logits = torch.randn(5, 255, generator=torch.Generator().manual_seed(0))
    expect = (torch.softmax(logits.double(), -1) @ th.bins.double()).float()
    torch.testing.assert_close(th.decode(logits), expect, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(th.decode((enc + 1e-12).log()), x, rtol=1e-4, atol=1e-3)


def test_world_model_loss_decreases_on_a_tiny_batch():
    from torchrl.trainers.algorithms import DreamerV3Optimizer

    torch.manual_seed(0)
    m = _tiny_model()
    batch = _synthetic_sequences()
    params = list(m.loss.model_loss.parameters())
    opt = DreamerV3Optimizer(params, lr=3e-3, warmup_steps=0)
    names = ("loss_model_reco", "loss_model_reward", "loss_model_continue")
    first = None
    for _ in range(30):
        losses, _ = m.loss.model_loss(m.sample(batch))
        total = sum(v.sum() for v in losses.values())
        opt.zero_grad()
        total.backward()
        opt.step()
        first = first or {k: losses.get(k).item() for k in names} | {"total": total.item()}
    assert total.item() < 0.75 * first["total"], (first, total.item())
    for k in names:
        assert losses.get(k).item() < first[k], (k, first[k], losses.get(k).item())
    # the KL terms are clamped at the free nats from below
    for k, coef in (("loss_model_dynamic", 1.0), ("loss_model_representation", 0.1)):
        assert losses.get(k).item() >= coef * 1.0 - 1e-6


def _hand_lambda_return(r, v, c, lam):
    """R_t = r_t + c_t ((1 - lam) v_t + lam R_{t+1}), R_{H-1} = r + c v: (N, H, 1) each."""
    out = torch.zeros_like(r)
    nxt = v[:, -1]
    for t in reversed(range(r.shape[1])):
        nxt = r[:, t] + c[:, t] * ((1 - lam) * v[:, t] + lam * nxt)
        out[:, t] = nxt
    return out


def test_imagination_returns_match_a_hand_computed_lambda_return():
    torch.manual_seed(0)
    m = _tiny_model(imag_horizon=3, lam=0.9)
    actor_loss = m.loss.actor_loss
    # a two-step example written out: gamma lives in the continuations
    r = torch.tensor([[[1.0], [2.0]]])
    v = torch.tensor([[[10.0], [20.0]]])
    c = torch.tensor([[[0.99], [0.5]]])
    r1 = 2.0 + 0.5 * 20.0
    r0 = 1.0 + 0.99 * (0.1 * 10.0 + 0.9 * r1)
    got = actor_loss.lambda_target(r, v, c)
    torch.testing.assert_close(got, torch.tensor([[[r0], [r1]]]))
    # and on a real imagined rollout from posterior states
    out = m.loss.model_loss.world_model(m.sample(_synthetic_sequences()))
    start = TensorDict({STATE: out.get(("next", STATE)).reshape(-1, 16).detach(),
                        BELIEF: out.get(("next", BELIEF)).reshape(-1, 32).detach()}, [32])
    losses, fake = actor_loss(start)
    assert fake.batch_size == (32, 3) and torch.isfinite(losses.get("loss_actor"))
    nxt = fake.get("next").select(STATE, BELIEF).clone()
    m.loss.value_loss.value_model(nxt)
    hand = _hand_lambda_return(fake.get(("next", "reward")), nxt.get("state_value"),
                               fake.get(("next", "continuation")), 0.9)  # fmt: skip
    torch.testing.assert_close(fake.get("lambda_target"), hand, rtol=1e-5, atol=1e-5)
    # the continuations carry the discount 1 - 1/333 and the actor trains on the total loss
    assert (fake.get(("next", "continuation")) < 1).all()
    total, _ = m.losses(_synthetic_sequences())
    total.backward()
    assert m.actor[0].module.net.model[0].weight.grad.abs().sum() > 0


def test_controller_round_trip_on_the_maze(tmp_path, monkeypatch):
    import lightning.pytorch as pl

    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller

    env = make("maze", seed=0)  # images on: 64 px, the 168-pad skin
    task = env.task
    monkeypatch.setenv("TACTIC_CHECKPOINTS", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="none.ckpt not found"):
        make_controller("dreamerv3", task=task, dreamerv3=str(tmp_path / "none.ckpt"))
    with pytest.raises(FileNotFoundError, match="dreamerv3.yaml"):  # says how to train one
        make_controller("dreamerv3", task=task)
    assert CONTROLLERS["dreamerv3"].uses_images
    torch.manual_seed(0)
    m = DreamerV3(n_taxels=task.n_taxels, image_size=(64, 64), qd_max=QD_MAX, **TINY)
    trainer = pl.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False,
                         enable_model_summary=False, max_epochs=0)  # fmt: skip
    trainer.strategy.connect(m)
    path = tmp_path / "dreamerv3_maze.ckpt"
    trainer.save_checkpoint(path, weights_only=True)
    ctrl = make_controller("dreamerv3", task=task, seed=0)  # found via $TACTIC_CHECKPOINTS
    ref = m.controller(seed=0)
    td = td0 = env.reset()
    ctrl.reset()
    ref.reset()
    limit = torch.tensor(QD_MAX)
    us = []
    for _ in range(3):
        u = ctrl(td).get(keys.ACTION)
        torch.testing.assert_close(u, ref(td.clone()).get(keys.ACTION), rtol=0, atol=0)
        assert u.shape == (7,) and torch.isfinite(u).all() and (u.abs() <= limit + 1e-6).all()
        us.append(u)
        td = env.step(td)["next"]
    env.close()
    # the filter carries state (later steps differ); a reset repeats the first action
    assert not torch.equal(us[0], us[2])
    ctrl.reset()
    torch.testing.assert_close(ctrl(td0.clone()).get(keys.ACTION), us[0], rtol=0, atol=0)
    # a checkpoint for another skin is refused with a message naming both
    env22 = make("maze-v0", seed=0, images=False)
    with pytest.raises(ValueError, match="taxels"):
        make_controller("dreamerv3", task=env22.task, dreamerv3=str(path))
    env22.close()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Synthetic episodes with 48 px images (the CNN needs >= 39, the decoder a multiple of 16)."""
    from tactic.testing.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "maze", rows=(12, 9, 10, 8),
                                  image_size=48)  # fmt: skip


def test_config_trains_through_tactic_fit(dataset, tmp_path, monkeypatch):
    from tactic.cli.fit import main

    monkeypatch.chdir(tmp_path)
    cfg = str(CONFIGS / "maze/dreamerv3.yaml")
    small = ["--model.init_args.deter", "32", "--model.init_args.units", "16",
             "--model.init_args.hidden", "16", "--model.init_args.imag_horizon", "3",
             "--data.init_args.horizon", "4", "--data.init_args.stride", "1",
             "--data.init_args.val_stride", "1"]  # fmt: skip
    argv = [
        "fit", "--config", cfg, "--data.init_args.root", str(dataset),
        "--data.init_args.batch_size", "2", "--trainer.fast_dev_run", "true",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
        *small,
    ]  # fmt: skip
    assert main(argv) == 0
    cli = main(["--config", cfg, "--data.init_args.root", str(dataset)], run=False)
    hp = cli.model.hparams
    assert hp.image_size == (48, 48) and hp.n_taxels == 22 and hp.horizon == 16
    assert hp.qd_max == pytest.approx(QD_MAX)
    assert cli.model.decode_images
