"""Diffusion Policy: the U-Net, the data windows, learning a known map, sampling, the controller
in the Maze, and the `tactic fit` config."""

from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.baselines.diffusion_policy.data import DiffusionPolicyDataModule, chunk_rows
from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy, ema_decay, slim_checkpoint
from tactic.baselines.diffusion_policy.unet import ConditionalUnet1D

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "maze" / "diffusion_policy.yaml"


def _stats(n_dof: int, lo: float = -1.5, hi: float = 1.5) -> dict:
    one = {"mean": [0.0] * n_dof, "std": [1.0] * n_dof, "min": [lo] * n_dof, "max": [hi] * n_dof}
    ee = {"mean": [0.0] * 3, "std": [1.0] * 3, "min": [-1.0] * 3, "max": [1.0] * 3}
    return {"action": one, "q": one, "qd": one, "ee_pos": ee}


def _tiny(**kw) -> DiffusionPolicy:
    opts = dict(n_taxels=4, n_dof=2, use_images=False, obs_horizon=2, pred_horizon=8,
                action_horizon=4, down_dims=(16, 32), step_dim=16, tactile_dim=4,
                taxel_channels=2, groups=4, stats=_stats(2))  # fmt: skip
    return DiffusionPolicy(**{**opts, **kw})


def test_unet_shape_and_conditioning():
    torch.manual_seed(0)
    net = ConditionalUnet1D(action_dim=3, cond_dim=5, down_dims=(8, 16, 32), step_dim=8, groups=4)
    x, c = torch.randn(4, 16, 3), torch.randn(4, 5)
    k = torch.tensor([0, 10, 50, 99])
    y = net(x, k, c)
    assert y.shape == (4, 16, 3)
    # both conditioning paths reach the output: the observation vector and the step k
    assert (net(x, k, c + 1.0) - y).abs().max() > 1e-4
    assert (net(x, k + 1, c) - y).abs().max() > 1e-4
    # the samples of a batch are independent (GroupNorm normalises per sample)
    torch.testing.assert_close(net(x[:1], k[:1], c[:1]), y[:1], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="not divisible"):
        net(torch.randn(1, 10, 3), k[:1], c[:1])


def test_ema_decay_is_the_reference_schedule():
    # 1 - (1 + s)^-0.75 with s = step - 1, capped at 0.9999
    assert ema_decay(0) == 0.0 and ema_decay(1) == 0.0
    assert ema_decay(2) == pytest.approx(1 - 2**-0.75)
    assert ema_decay(10**9) == 0.9999


def test_chunk_rows_pad_both_episode_ends():
    o, a = chunk_rows(0, 6, obs_horizon=3, pred_horizon=5)
    assert o.tolist() == [0, 0, 0] and a.tolist() == [0, 0, 0, 1, 2]
    o, a = chunk_rows(4, 6, obs_horizon=2, pred_horizon=5)
    assert o.tolist() == [3, 4] and a.tolist() == [3, 4, 5, 5, 5]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from tactic.testing.data import make_synthetic_dataset

    return make_synthetic_dataset(tmp_path_factory.mktemp("dp") / "maze", rows=(20, 15, 30, 12))


def test_datamodule_serves_expert_chunks_only(dataset):
    dm = DiffusionPolicyDataModule(str(dataset), obs_horizon=2, pred_horizon=8, batch_size=4,
                                   val_fraction=0.0)  # fmt: skip
    assert [e["kind"] for e in dm.store.entries] == ["expert", "expert"]
    dm.setup()
    assert len(dm.train_set) == (20 - 1) + (30 - 1)  # every row with an executed command
    s = dm.train_set.sample(0, 18)  # the last command of the 20-row episode
    ep = dm.train_set._episodes()[0]
    torch.testing.assert_close(s.get(keys.Q), ep.get(keys.Q)[17:19])
    act = s.get(keys.ACTION)
    torch.testing.assert_close(act[:3], ep.get(keys.ACTION)[17:20])
    assert act.shape == (8, 7) and (act[2:] == 0).all()  # past the end: the zero padding
    batch = next(iter(dm.train_dataloader()))
    assert batch.batch_size == (4,) and batch.get(keys.RGB).shape == (4, 2, 16, 16, 3)
    # statistics of the expert episodes alone
    acts = torch.cat([e.get(keys.ACTION)[:-1] for e in dm.store.episodes])
    torch.testing.assert_close(dm.stats["action"]["max"], acts.max(0).values)


def _known_map_batch(b: int, g: torch.Generator, t_p: int = 8) -> TensorDict:
    """Observations with q ~ U(-1, 1)^2 and the expert chunk a_j = (q0 + 0.5 q1, -q1) (every
    step of the chunk): the action is a known function of the observation."""
    q = torch.rand(b, 2, generator=g) * 2 - 1
    a = torch.stack([q[:, 0] + 0.5 * q[:, 1], -q[:, 1]], dim=-1)
    quat = torch.tensor([1.0, 0, 0, 0])
    return TensorDict({
        keys.Q: q[:, None].expand(b, 2, 2).clone(), keys.QD: torch.zeros(b, 2, 2),
        keys.EE_POS: torch.zeros(b, 2, 3), keys.EE_QUAT: quat.expand(b, 2, 4).clone(),
        keys.TACTILE: torch.zeros(b, 2, 4), keys.GOAL_POS: torch.zeros(b, 3),
        keys.GOAL_QUAT: quat.expand(b, 4).clone(), keys.ACTION: a[:, None].expand(b, t_p, 2),
    }, batch_size=[b])  # fmt: skip


def _train(policy: DiffusionPolicy, steps: int, batch: int, ema_max: float) -> list[float]:
    """Plain AdamW on the known map (EMA updated as in training); the losses per step."""
    policy.train()
    opt = torch.optim.AdamW(policy.net.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for step in range(1, steps + 1):
        loss = policy.loss(_known_map_batch(batch, g), generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        decay = ema_decay(step, max_value=ema_max)
        with torch.no_grad():
            for pe, p in zip(policy.ema.parameters(), policy.net.parameters(), strict=True):
                pe.lerp_(p, 1 - decay)
    return losses


def test_denoising_loss_decreases_on_a_known_map():
    torch.manual_seed(0)
    losses = _train(_tiny(), steps=100, batch=32, ema_max=0.9)
    assert np.mean(losses[-20:]) < 0.6 * np.mean(losses[:20])


@pytest.mark.slow
def test_trained_sampler_reproduces_a_known_map():
    torch.manual_seed(0)
    policy = _tiny(down_dims=(32, 64), step_dim=32, ema_max=0.99)
    losses = _train(policy, steps=400, batch=64, ema_max=0.99)
    assert np.mean(losses[-50:]) < 0.5 * np.mean(losses[:50])
    policy.eval()
    test = _known_map_batch(64, torch.Generator().manual_seed(1))
    true = policy.executed(test.get(keys.ACTION))
    pred = policy.executed(policy.sample(test, steps=10, seed=0))
    assert pred.shape == (64, 4, 2)
    rmse = float((pred - true).pow(2).mean().sqrt())
    unconditional = float((true - true.mean((0, 1))).pow(2).mean().sqrt())  # ~0.65 rad/s
    assert rmse < 0.2 and rmse < unconditional / 3  # rad/s, on targets spanning +-1.5


def test_ddim_sampling_is_deterministic_given_a_seed():
    policy = _tiny().eval()
    batch = _known_map_batch(3, torch.Generator().manual_seed(0))
    a = policy.sample(batch, seed=7)
    torch.testing.assert_close(policy.sample(batch, seed=7), a, rtol=0, atol=0)
    assert (policy.sample(batch, seed=8) - a).abs().max() > 1e-6
    assert policy.ddim.config.num_train_timesteps == 100
    assert policy.ddpm.config.beta_schedule == "squaredcos_cap_v2"


def _save(policy: DiffusionPolicy, path: Path) -> Path:
    torch.save({"state_dict": policy.state_dict(), "hyper_parameters": dict(policy.hparams)},
               path)  # fmt: skip
    return path


def test_checkpoint_round_trip_gives_identical_chunks(tmp_path):
    torch.manual_seed(1)
    policy = _tiny()
    with torch.no_grad():  # EMA weights unlike the trained ones: the slim file keeps the EMA
        for p in policy.ema.parameters():
            p.add_(0.01 * torch.randn_like(p))
    policy.eval()
    full = _save(policy, tmp_path / "full.ckpt")
    slim = slim_checkpoint(full, tmp_path / "slim.ckpt")
    batch = _known_map_batch(2, torch.Generator().manual_seed(0))
    want = policy.sample(batch, seed=3)
    for path in (full, slim):
        got = DiffusionPolicy.load(path).sample(batch, seed=3)
        torch.testing.assert_close(got, want, rtol=0, atol=0)
    torch.testing.assert_close(DiffusionPolicy.load(slim).action_max, policy.action_max)
    with pytest.raises(ValueError, match="not a DiffusionPolicy checkpoint"):
        torch.save({"state_dict": {}, "hyper_parameters": {"lr": 1.0}}, tmp_path / "x.ckpt")
        DiffusionPolicy.load(tmp_path / "x.ckpt")


def test_controller_runs_closed_loop_in_the_maze(tmp_path):
    from tactic.envs import make
    from tactic.planners.controller import CONTROLLERS, make_controller
    from tactic.planners.interfaces import Controller

    env = make("maze", seed=0, images=True, image_size=16)
    n, ns = env.task.n_dof, env.task.n_taxels
    stats = _stats(n, lo=-0.5, hi=0.5)
    policy = DiffusionPolicy(n_taxels=ns, n_dof=n, image_size=(16, 16), pred_horizon=8,
                             action_horizon=4, down_dims=(8, 16), step_dim=8, groups=4,
                             image_channels=(4, 8), image_dim=8, tactile_dim=4,
                             taxel_channels=2, stats=stats)  # fmt: skip
    path = _save(policy.eval(), tmp_path / "dp.ckpt")
    assert CONTROLLERS["diffusion-policy"].uses_images
    ctrl = make_controller("diffusion-policy", task=env.task, diffusion_policy=str(path))
    assert isinstance(ctrl, Controller)
    calls = []
    sample = ctrl.policy.sample
    ctrl.policy.sample = lambda *a, **k: calls.append(1) or sample(*a, **k)
    ctrl.reset()
    env.set_seed(0)
    td = env.reset()
    out = env.rollout(9, policy=ctrl, auto_reset=False, tensordict=td)
    u = out.get(keys.ACTION)
    assert u.shape == (9, n) and torch.isfinite(u).all()
    assert (u.abs() <= env.robot.qd_max + 1e-6).all()
    assert len(calls) == 3  # a chunk every T_a = 4 steps: steps 0, 4, 8
    # the same seeded episode again after reset: the same commands
    ctrl.reset()
    env.set_seed(0)
    again = env.rollout(9, policy=ctrl, auto_reset=False, tensordict=env.reset())
    torch.testing.assert_close(again.get(keys.ACTION), u)
    env.close()
    with pytest.raises(FileNotFoundError, match="not found"):
        make_controller("diffusion-policy", diffusion_policy=str(tmp_path / "missing.ckpt"))
    with pytest.raises(ValueError, match="taxels"):  # a policy of another skin
        other = DiffusionPolicy(n_taxels=22, n_dof=n, use_images=False, pred_horizon=8,
                                action_horizon=4, down_dims=(8, 16), step_dim=8, groups=4,
                                tactile_dim=4, taxel_channels=2, stats=stats)  # fmt: skip
        make_controller("diffusion-policy", task=env.task,
                        diffusion_policy=str(_save(other, tmp_path / "o.ckpt")))  # fmt: skip


def test_config_runs_fast_dev_run(dataset, tmp_path, monkeypatch):
    from tactic.cli.fit import main

    monkeypatch.chdir(tmp_path)
    args = ["fit", "--config", str(CONFIG), "--data.init_args.root", str(dataset),
            "--data.init_args.batch_size", "4", "--trainer.fast_dev_run", "true"]  # fmt: skip
    assert main(args) == 0
