"""The V-JEPA 2-AC-style predictor: rotary positions, the block-causal mask, shapes and
causality, training on stored episodes, checkpoint round trips and the CPU config."""

import math
from pathlib import Path

import pytest
import torch

pytest.importorskip("transformers")

from tactic import keys  # noqa: E402
from tactic.data.datamodule import EpisodeDataModule  # noqa: E402
from tactic.models.vjepa_ac import (  # noqa: E402
    VJEPA2AC,
    ACPredictor,
    block_causal_mask,
    rope_3d,
    rope_rotate,
    rope_tables,
    token_positions,
)
from tactic.testing.data import make_synthetic_dataset  # noqa: E402
from tactic.testing.models import quiet_trainer, tiny_vjepa_ac  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


# ---------------------------------------------------------------------------- pure math
def test_rope_is_a_rotation_with_relative_inner_products():
    torch.manual_seed(0)
    x, y = torch.randn(5, 8), torch.randn(5, 8)
    pos = torch.tensor([0.0, 1.0, 2.0, 5.0, -3.0])
    rx = rope_rotate(x, pos)
    assert torch.allclose(rx.norm(dim=-1), x.norm(dim=-1), atol=1e-5)  # norm kept
    assert torch.equal(rope_rotate(x, torch.zeros(5)), x)  # position 0: identity
    # <R(p) x, R(p') y> depends on p - p' only: shift both by the same amount
    a = (rope_rotate(x, pos) * rope_rotate(y, pos + 2.0)).sum(-1)
    b = (rope_rotate(x, pos + 7.0) * rope_rotate(y, pos + 9.0)).sum(-1)
    assert torch.allclose(a, b, atol=1e-4)
    # against the explicit 2 x 2 rotation of each (x_i, x_{i + d/2}) pair
    d, p = 8, 3.0
    ref = x[3].clone()
    for i in range(d // 2):
        th = p / 10000 ** (2 * i / d)
        c, s = math.cos(th), math.sin(th)
        ref[i], ref[i + d // 2] = (
            c * x[3, i] - s * x[3, i + d // 2],
            s * x[3, i] + c * x[3, i + d // 2],
        )
    assert torch.allclose(rope_rotate(x[3:4], torch.tensor([p]))[0], ref, atol=1e-5)


def test_rope_3d_rotates_each_axis_chunk():
    torch.manual_seed(0)
    x = torch.randn(2, 4, 14)  # 14 = 3 chunks of 4 + 2 unrotated
    pos = torch.tensor([[1, 0, 0], [0, 2, 0], [0, 0, 3], [1, 2, 3]])
    out = rope_3d(x, pos)
    assert torch.equal(out[..., 12:], x[..., 12:])
    assert torch.allclose(out[:, 0, :4], rope_rotate(x[:, 0:1, :4], pos[0:1, 0])[:, 0])
    assert torch.equal(out[:, 0, 4:12], x[:, 0, 4:12])  # rows/cols at 0 for token 0
    assert torch.allclose(out[:, 2, 8:12], rope_rotate(x[:, 2:3, 8:12], pos[2:3, 2])[:, 0])
    # the tables the blocks use give the same rotation
    for d in (14, 12, 16, 5):
        y = torch.randn(3, 4, d)
        cos, sin, perm = rope_tables(pos, d)
        assert torch.allclose(y * cos + y[..., perm] * sin, rope_3d(y, pos), atol=1e-6)


def test_block_causal_mask_and_positions_brute_force():
    F_, T = 3, 4
    m = block_causal_mask(F_, T)
    for i in range(F_ * T):
        for j in range(F_ * T):
            assert bool(m[i, j]) == (j // T <= i // T)
    pos = token_positions(2, (2, 3), n_cond=2)
    assert pos.shape == (2 * (2 + 6), 3)
    assert pos[:2].tolist() == [[0, 0, 0], [0, 0, 0]]  # action, state of frame 0
    assert pos[2:8].tolist() == [[0, r, c] for r in range(2) for c in range(3)]
    assert pos[8:10].tolist() == [[1, 0, 0], [1, 0, 0]]


# ---------------------------------------------------------------------------- the network
def test_cached_frames_give_the_full_forward():
    """forward_cached over frames 2..4 after a cache of frames 0..1 = forward over 0..4."""
    torch.manual_seed(0)
    net = ACPredictor(latent_dim=12, grid=(2, 2), n_action=3, n_state=6, dim=18, depth=3,
                      heads=3).eval()  # fmt: skip
    z, a, s = torch.randn(2, 5, 4, 12), torch.randn(2, 5, 3), torch.randn(2, 5, 6)
    full = net(z, a, s)
    head, past = net.forward_cached(z[:, :2], a[:, :2], s[:, :2])
    tail, cache = net.forward_cached(z[:, 2:], a[:, 2:], s[:, 2:], past, first_frame=2)
    assert torch.allclose(torch.cat([head, tail], 1), full, atol=1e-5)
    assert cache[0][0].shape == (2, 3, 5 * 6, 6)  # (B, heads, frames x tokens, head width)
    for t in range(2, 5):  # one frame at a time
        one, past = net.forward_cached(z[:, t : t + 1], a[:, t : t + 1], s[:, t : t + 1], past,
                                       first_frame=t)  # fmt: skip
        assert torch.allclose(one[:, 0], full[:, t], atol=1e-5)
    # a batch-1 cache serves a batch of candidates
    _, p1 = net.forward_cached(z[:1, :2], a[:1, :2], s[:1, :2])
    many, _ = net.forward_cached(z[:1, 2:3].expand(4, -1, -1, -1), torch.randn(4, 1, 3),
                                 s[:1, 2:3].expand(4, -1, -1), p1, first_frame=2)  # fmt: skip
    assert many.shape == (4, 1, 4, 12)


def test_predictor_shapes_and_block_causality():
    """Changing frame t+1's tokens, action or state leaves the outputs of frames <= t."""
    torch.manual_seed(0)
    net = ACPredictor(latent_dim=12, grid=(2, 2), n_action=3, n_state=6, dim=16, depth=2,
                      heads=2).eval()  # fmt: skip
    z, a, s = torch.randn(2, 5, 4, 12), torch.randn(2, 5, 3), torch.randn(2, 5, 6)
    out = net(z, a, s)
    assert out.shape == (2, 5, 4, 12)
    for t in range(4):
        for which in range(3):
            z2, a2, s2 = z.clone(), a.clone(), s.clone()
            (z2, a2, s2)[which][:, t + 1 :] += 10 * torch.randn_like(
                (z2, a2, s2)[which][:, t + 1 :]
            )
            out2 = net(z2, a2, s2)
            assert torch.equal(out2[:, : t + 1], out[:, : t + 1])
            assert not torch.allclose(out2[:, t + 1], out[:, t + 1])
    # and the action of frame t reaches frame t's prediction (the same block)
    a3 = a.clone()
    a3[:, 2] += 1.0
    assert not torch.allclose(net(z, a3, s)[:, 2], out[:, 2])


def test_model_rollout_shapes_and_causality():
    torch.manual_seed(0)
    m = tiny_vjepa_ac().eval()
    P, d = m.tokens_per_frame, m.latent_dim
    z, q, a = torch.randn(1, 2, P, d), torch.randn(1, 2, 7), torch.randn(1, 1, 7)
    u, q_f = torch.randn(6, 4, 7), torch.randn(6, 4, 7)
    with torch.no_grad():
        out = m.rollout(z, q, a, u, q_f)
        assert out.shape == (6, 4, P, d)
        # step h depends on the candidate actions up to h only, and on the states before it
        u2, q2 = u.clone(), q_f.clone()
        u2[:, 2:] += 1.0
        q2[:, 1:] += 1.0  # the state of frame t+2 on: an input of steps 3 and 4 only
        out2 = m.rollout(z, q, a, u2, q2)
        assert torch.equal(out2[:, :2], out[:, :2]) and not torch.allclose(out2[:, 2], out[:, 2])
        # the last state is not an input; particles are independent and N = 1 contexts broadcast
        q3 = q_f.clone()
        q3[:, -1] += 5.0
        assert torch.equal(m.rollout(z, q, a, u, q3), out)
        assert torch.allclose(m.rollout(z, q, a, u[2:3], q_f[2:3]), out[2:3], atol=1e-5)
        # the cached rollout (each frame computed once) is the full re-run at every step
        ref = m.rollout(z, q, a, u, q_f, use_cache=False)
        assert torch.allclose(out, ref, atol=1e-5)
        one = m.rollout(z[:, 1:], q[:, 1:], None, u, q_f)  # c = 1: no shared prefix
        assert torch.allclose(one, m.rollout(z[:, 1:], q[:, 1:], None, u, q_f, use_cache=False),
                              atol=1e-5)  # fmt: skip
        # normalised predictions (the V-JEPA 2-AC representations)
        assert torch.allclose(out.mean(-1), torch.zeros(6, 4, P), atol=1e-5)


# ---------------------------------------------------------------------------- data and training
@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Stored episodes in the collected format (16 px images), read by EpisodeDataModule."""
    return make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "syn", rows=(30, 28, 36, 26))


def _datamodule(root, **kw):
    kw = {"context": 2, "horizon": 4, "batch_size": 4, **kw}
    dm = EpisodeDataModule(str(root), **kw)
    dm.setup("fit")
    return dm


def test_frames_of_a_window(dataset):
    dm = _datamodule(dataset, context=4, horizon=5)
    batch = next(iter(dm.train_dataloader()))  # (B, 9) rows
    m = tiny_vjepa_ac(frame_stride=3, context=4, horizon=5, stats=dm.stats)
    assert m.window_frames == 3 and m.context_frames == 2
    z, q, a = m.frames(batch)
    assert z.shape == (4, 3, m.tokens_per_frame, m.latent_dim)
    assert torch.equal(q, batch.get(keys.Q)[:, [0, 3, 6]])
    act = batch.get(keys.ACTION)
    assert torch.allclose(a[:, 1], act[:, 3:6].mean(1))  # frame 1: mean of rows 3, 4, 5
    assert torch.equal(z[:, 1], m.encode_frames(batch.get(keys.RGB)[:, 3]))
    with pytest.raises(KeyError, match="RGB"):
        m.frames(batch.exclude(keys.RGB))
    with pytest.raises(ValueError, match="lengthen the horizon"):
        tiny_vjepa_ac(frame_stride=3, context=4, horizon=5, context_frames=3)


def test_a_few_training_steps_lower_the_loss(dataset):
    dm = _datamodule(dataset)
    batch = next(iter(dm.train_dataloader()))
    torch.manual_seed(0)
    m = tiny_vjepa_ac(stats=dm.stats, frame_stride=1)
    opt = m.configure_optimizers()
    frames = m.frames(batch)  # the encoder is frozen: encode the batch once
    first = {k: float(v) for k, v in m.losses(batch).items()}
    for _ in range(20):
        terms = m.latent_losses(*frames)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
    last = {k: float(v) for k, v in m.losses(batch).items()}
    assert last["loss"] < 0.8 * first["loss"], (first, last)
    assert last["teacher"] < first["teacher"] and last["rollout"] < first["rollout"]
    # only the predictor trains; the encoder is frozen
    assert all(not p.requires_grad for p in m.encoder.parameters())
    assert {id(p) for g in opt.param_groups for p in g["params"]} == {
        id(p) for p in m.predictor.parameters()
    }


def test_checkpoint_and_pretrained_round_trips(dataset, tmp_path):
    dm = _datamodule(dataset)
    torch.manual_seed(0)
    m = tiny_vjepa_ac(stats=dm.stats, frame_stride=2, context=2, horizon=4)
    trainer = quiet_trainer(max_steps=2, limit_val_batches=1)
    trainer.fit(m, dm)
    path = tmp_path / "vjepa_ac.ckpt"
    trainer.save_checkpoint(path)
    m.eval()
    back = VJEPA2AC.load(path)
    assert not back.training and back.frame_stride == 2 and back.n_dof == 7
    assert back.hparams.action_mean == pytest.approx(dm.stats["action"]["mean"].tolist())
    P, d = m.tokens_per_frame, m.latent_dim
    torch.manual_seed(1)
    args = (torch.randn(1, 2, P, d), torch.randn(1, 2, 7), torch.randn(1, 1, 7),
            torch.randn(3, 3, 7), torch.randn(3, 3, 7))  # fmt: skip
    rgb = torch.randint(0, 256, (2, 16, 16, 3), dtype=torch.uint8)
    with torch.no_grad():
        assert torch.equal(back.rollout(*args), m.rollout(*args))
    assert torch.equal(back.encode_frames(rgb), m.encode_frames(rgb))  # the frozen encoder too
    # another structure is refused with the differing keys named
    with pytest.raises(ValueError, match="pred_dim"):
        VJEPA2AC.load(path, pred_dim=64)
    # a named encoder folder must exist (no silent fall back to encoder_config)
    with pytest.raises(FileNotFoundError, match="vjepa2-vitg"):
        tiny_vjepa_ac(encoder_path=str(tmp_path / "missing"))
    d = m.save_pretrained(tmp_path / "pretrained")
    again = VJEPA2AC.from_pretrained(d)
    with torch.no_grad():
        assert torch.equal(again.rollout(*args), m.rollout(*args))


def test_cpu_config_trains_through_tactic_fit(dataset, tmp_path, monkeypatch):
    """configs/reach/vjepa_ac_cpu.yaml (the SMALL encoder at 64 px) runs a fast_dev_run on
    stored episodes; the dataset's statistics and window are linked into the model."""
    from tactic.cli.fit import main

    monkeypatch.chdir(tmp_path)
    cfg = CONFIGS / "reach" / "vjepa_ac_cpu.yaml"
    argv = ["--config", str(cfg), "--data.init_args.root", str(dataset)]
    cli = main(argv, run=False)
    hp, dm = cli.model.hparams, cli.datamodule
    assert hp.action_mean == pytest.approx(dm.stats["action"]["mean"].tolist())
    assert (hp.context, hp.horizon, hp.n_dof) == (dm.context, dm.horizon, dm.n_dof)
    assert cli.model.window_frames >= cli.model.context_frames + 1
    argv = [
        "fit", *argv, "--data.init_args.batch_size", "2", "--trainer.fast_dev_run", "true",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
    ]  # fmt: skip
    assert main(argv) == 0


# ---------------------------------------------------------------------------- collected data
@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """Episodes collected on a real task (the Maze, 32 px images) with the ``ci`` preset
    shortened as in tests/data/test_collect.py: one expert and one random-play episode."""
    from tactic.data.collect import collect
    from tactic.data.drivers import TrackConfig
    from tactic.data.presets import preset

    cfg = preset("ci", n_expert=1, n_random=1, random_seconds=0.5, expert_seconds=8.0,
                 image_size=32, track=TrackConfig(kp=6.0, speed=(1.2, 1.2)))  # fmt: skip
    root = tmp_path_factory.mktemp("collect") / "maze_ci"
    collect(root, cfg, workers=1, progress=False)
    return root


@pytest.mark.slow
def test_trains_on_collected_episodes(collected, tmp_path, monkeypatch):
    """Stored episodes of a real task through EpisodeDataModule: frames of rendered images,
    a few predictor steps lower the loss, and the CPU config runs through ``tactic fit``."""
    from tactic.cli.fit import main

    dm = _datamodule(collected, context=4, horizon=8, val_fraction=0.0)
    batch = next(iter(dm.train_dataloader()))
    torch.manual_seed(0)
    m = tiny_vjepa_ac(stats=dm.stats, frame_stride=4, context=4, horizon=8)
    z, q, a = frames = m.frames(batch)
    assert z.shape[1] == 3 and torch.equal(q, batch.get(keys.Q)[:, [0, 4, 8]])
    opt = m.configure_optimizers()
    first = float(m.latent_losses(*frames)["loss"])
    for _ in range(20):
        loss = m.latent_losses(*frames)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(m.latent_losses(*frames)["loss"]) < 0.8 * first
    monkeypatch.chdir(tmp_path)
    argv = [
        "fit", "--config", str(CONFIGS / "reach" / "vjepa_ac_cpu.yaml"),
        "--data.init_args.root", str(collected), "--data.init_args.batch_size", "2",
        "--data.init_args.val_fraction", "0.0", "--trainer.fast_dev_run", "true",
        "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
    ]  # fmt: skip
    assert main(argv) == 0


def test_a_released_format_encoder_folder_trains_and_its_checkpoint_needs_no_folder(
    dataset, tmp_path
):
    """encoder_path: a V-JEPA 2 folder in Hugging Face format (a tiny random one, the files of
    the released checkpoints) is the frozen encoder; the checkpoint rebuilds without it."""
    import shutil

    from tactic.models.vjepa import VJEPA2Encoder
    from tactic.testing.models import write_tiny_vjepa2

    folder = write_tiny_vjepa2(tmp_path / "vjepa2-tiny", seed=5)
    dm = _datamodule(dataset)
    m = tiny_vjepa_ac(stats=dm.stats, encoder_path=str(folder), encoder_config=None)
    rgb = torch.randint(0, 256, (3, 16, 16, 3), dtype=torch.uint8)
    want = VJEPA2Encoder(folder).encode(rgb)
    assert torch.equal(m.encode_frames(rgb), want)
    trainer = quiet_trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(m, dm)
    trainer.save_checkpoint(tmp_path / "ac.ckpt")
    shutil.rmtree(folder)
    back = VJEPA2AC.load(tmp_path / "ac.ckpt")
    assert torch.equal(back.encode_frames(rgb), want)
    assert back.hparams.encoder_config["hidden_size"] == 32
