"""World model (C1 + C3): causal mask, AdaLN, CoordConv, losses, metrics, overfit, checkpoints."""

import math

import pytest
import torch

from tactic import keys
from tactic.models import DraftWorldModel, WorldModel
from tactic.models.encoders import TaxelEncoder, preprocess_images
from tactic.models.heads import joints_to_sincos, sincos_to_joints
from tactic.models.losses import (
    auroc_from_histogram,
    contact_histogram,
    f1_from_histogram,
    latent_losses,
    teacher_forced,
)
from tactic.models.predictor import (
    ActionEncoder,
    AdaLNBlock,
    LatentPredictor,
    frame_causal_mask,
    sliding_window_rollout,
)
from tactic.models.world_model import slim_checkpoint
from tactic.testing.models import quiet_trainer, synthetic_batch, tiny_world_model


def _randomize(module: torch.nn.Module, seed: int = 0, std: float = 0.2) -> None:
    """Replace the zero initialisation so that every path carries signal."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * std)


def _predictor(**kw) -> LatentPredictor:
    torch.manual_seed(0)
    return LatentPredictor(latent_dim=12, action_dim=4, context=3, dim=16, depth=2, heads=4, **kw)


def test_frame_causal_mask_is_lower_triangular():
    m = frame_causal_mask(4)
    assert m.dtype == torch.bool and torch.equal(m, torch.tril(torch.ones(4, 4)).bool())


def test_predictor_is_frame_causal():
    f = _predictor()
    _randomize(f)
    z, c = torch.randn(2, 3, 12), torch.randn(2, 3, 4)
    out = f(z, c)
    z2, c2 = z.clone(), c.clone()
    z2[:, 2] += 5.0  # a later frame and its action change ...
    c2[:, 2] -= 3.0
    out2 = f(z2, c2)
    torch.testing.assert_close(out2[:, :2], out[:, :2], rtol=0, atol=1e-6)  # ... earlier don't
    assert (out2[:, 2] - out[:, 2]).abs().max() > 1e-3
    z3 = z.clone()
    z3[:, 0] += 5.0  # an earlier frame changes every later output
    assert ((f(z3, c) - out)[:, 1:].abs().amax(-1) > 1e-3).all()


def test_causal_mask_buffer_is_not_persistent_and_moves_with_module():
    f = _predictor()
    assert "causal_mask" not in f.state_dict()
    assert f.to(torch.float64).causal_mask.dtype == torch.bool  # stays a bool mask


def test_adaln_zero_init_is_identity():
    blk = AdaLNBlock(16, 4, cond_dim=4)
    x, c = torch.randn(3, 3, 16), torch.randn(3, 3, 4)
    torch.testing.assert_close(blk(x, c, frame_causal_mask(3)), x)
    f = _predictor()
    z = torch.randn(2, 3, 12)
    torch.testing.assert_close(f.step(z, torch.randn(2, 3, 4)), z[:, -1])  # copies z_t at init


def test_actions_condition_the_predictions():
    f, enc = _predictor(), ActionEncoder(action_dim=4, n_dof=7)
    _randomize(f)
    z = torch.randn(1, 3, 12).expand(2, -1, -1)
    u = torch.randn(1, 10, 7).repeat(2, 1, 1)
    u[1, 2:] += 1.0  # the second particle gets other future actions
    out = sliding_window_rollout(f.step, z, enc(u))
    assert out.shape == (2, 8, 12)
    assert (out[0] - out[1]).abs().amax(-1).min() > 1e-4  # every step differs
    for blk in f.blocks:  # no AdaLN: actions have no influence
        torch.nn.init.zeros_(blk.ada[1].weight)
    torch.nn.init.zeros_(f.final_ada[1].weight)
    out = sliding_window_rollout(f.step, z, enc(u))
    torch.testing.assert_close(out[0], out[1])


def test_action_encoder_normalises_with_stored_statistics():
    enc = ActionEncoder(action_dim=3, mean=[1.0] * 7, std=[2.0] * 7)
    assert {"mean", "std"} <= set(enc.state_dict())
    a = torch.randn(4, 5, 7)
    ref = torch.nn.functional.linear((a - 1.0) / 2.0, enc.conv.weight[..., 0], enc.conv.bias)
    torch.testing.assert_close(enc(a), ref)
    with pytest.raises(ValueError, match="7 entries"):
        ActionEncoder(n_dof=7, mean=[0.0] * 6)


def test_sliding_window_rollout_matches_a_manual_loop():
    f = _predictor()
    _randomize(f)
    z, c = torch.randn(3, 3, 12), torch.randn(3, 2 + 5, 4)
    out = sliding_window_rollout(f.step, z, c)
    win = list(z.unbind(1))
    for i in range(5):
        nxt = f.step(torch.stack(win[-3:], 1), c[:, i : i + 3])
        torch.testing.assert_close(out[:, i], nxt)
        win.append(nxt)


def test_last_token_step_and_cached_rollout_equal_the_full_forward():
    """step() runs only the last token through the last block, rollout() reuses the input
    projections; both must equal the plain all-token forward pass."""
    f = _predictor()
    _randomize(f)
    z, c = torch.randn(4, 3, 12), torch.randn(4, 2 + 6, 4)
    for l in (1, 2, 3):
        torch.testing.assert_close(f.step(z[:, :l], c[:, :l]), f(z[:, :l], c[:, :l])[:, -1])
    ref = sliding_window_rollout(lambda zz, cc: f(zz, cc)[:, -1], z, c)
    torch.testing.assert_close(f.rollout(z, c), ref)
    with pytest.raises(ValueError, match="action embeddings"):
        f.rollout(z, c[:, :2])


def test_coordconv_makes_taxel_features_position_sensitive():
    torch.manual_seed(0)
    f = torch.zeros(2, 22)
    f[0, 6], f[1, 14] = 8.0, 8.0  # the same contact at two places along the arm
    # a plain convolution is translation-equivariant: the feature map just shifts by 8 taxels
    plain = TaxelEncoder(out_dim=16, n_taxels=22, coords=False).features(f)
    torch.testing.assert_close(plain[1, :, 9:19], plain[0, :, 1:11])
    # with the taxel index as a channel the same contact gives location-dependent features
    coord = TaxelEncoder(out_dim=16, n_taxels=22).features(f)
    assert (coord[1, :, 9:19] - coord[0, :, 1:11]).abs().max() > 1e-3
    enc = TaxelEncoder(out_dim=16, n_taxels=22)
    out = enc(f)
    assert out.shape == (2, 16) and (out[0] - out[1]).abs().max() > 1e-3
    with pytest.raises(ValueError, match="22 taxels"):
        enc(torch.zeros(1, 21))


def test_image_preprocessing_replicates_and_normalises():
    rgb = torch.full((2, 4, 4, 3), 255, dtype=torch.uint8)
    depth, mask = torch.full((2, 4, 4), 1.0), torch.full((2, 4, 4), 0.5)
    x = preprocess_images(rgb, depth, mask, depth_max=2.0)
    assert x.shape == (3, 2, 3, 4, 4)
    std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]
    mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
    torch.testing.assert_close(x[1, 0], (0.5 - mean) / std * torch.ones(3, 4, 4))  # 1 m / 2 m
    torch.testing.assert_close(x[2, 0], x[1, 0])
    assert preprocess_images(rgb, depth, None).shape[0] == 2


def test_sincos_round_trip():
    q = torch.rand(5, 7) * 6 - 3
    torch.testing.assert_close(sincos_to_joints(joints_to_sincos(q)), q)


def test_multistep_loss_matches_a_direct_computation():
    torch.manual_seed(0)
    A = torch.randn(8, 8) * 0.3

    def step(zw, cw):  # a linear "predictor" over the window
        return zw[:, -1] @ A + zw[:, 0] * 0.1 + cw[:, -1].sum(-1, keepdim=True)

    z, c, L = torch.randn(2, 7, 8), torch.randn(2, 7, 3), 3
    teacher, multi, z_hat = latent_losses(step, z, c, L, k_roll=3, lam=0.25)
    H = 4
    t_ref, m_ref = 0.0, 0.0
    for k in range(H):
        pred = step(z[:, k : k + L], c[:, k : k + L])
        torch.testing.assert_close(z_hat[:, k], pred)
        t_ref = t_ref + ((pred - z[:, k + L]) ** 2).mean(-1)
    for kk in (2, 3):
        errs = []
        for s in range(H - kk + 1):
            win = list(z[:, s : s + L].unbind(1))
            for j in range(kk):
                nxt = step(torch.stack(win[-L:], 1), c[:, s + j : s + j + L])
                win.append(nxt)
            errs.append(((nxt - z[:, s + L - 1 + kk]) ** 2).mean(-1))
        m_ref = m_ref + 0.25 * torch.stack(errs).mean()
    torch.testing.assert_close(teacher, t_ref.mean())
    torch.testing.assert_close(multi, m_ref.mean())
    torch.testing.assert_close(teacher_forced(step, z, c, L), z_hat)


def test_contact_metrics_match_exact_definitions():
    g = torch.Generator().manual_seed(0)
    labels = torch.rand(500, generator=g) < 0.3
    # scores on bin centres, so binning loses nothing and the rank AUROC is exact
    probs = ((torch.rand(500, generator=g) * 0.6 + 0.4 * labels) * 100).floor() / 100 + 0.005
    h = contact_histogram(probs, labels)
    pos, neg = probs[labels], probs[~labels]
    gt = (pos[:, None] > neg[None]).double() + 0.5 * (pos[:, None] == neg[None]).double()
    assert auroc_from_histogram(h) == pytest.approx(gt.mean().item(), abs=1e-9)
    pred = probs >= 0.5
    tp, fp = (pred & labels).sum().item(), (pred & ~labels).sum().item()
    fn = (~pred & labels).sum().item()
    assert f1_from_histogram(h) == pytest.approx(2 * tp / (2 * tp + fp + fn))
    assert math.isnan(auroc_from_histogram(contact_histogram(probs, torch.zeros(500))))


def test_latent_shapes_and_ablation_widths(wm_data):
    b = synthetic_batch(2, 11, 16)
    for kw, d in (({}, 96), ({"use_tactile": False}, 72), ({"use_tactile": False,
                  "use_mask": False}, 56)):  # fmt: skip
        m = tiny_world_model(wm_data, **kw)
        z = m.encode(b)
        assert z.shape == (2, 11, d) and m.latent_dim == d
        assert m.rollout(z[:1, :3], b[keys.ACTION][:, 2:10]).shape == (2, 8, d)
        assert m.decode_contacts(z).shape == (2, 11, 22)
        assert m.decode_joints(z).shape == (2, 11, 14)
    # the mask really is dropped: changing it changes nothing without use_mask
    m = tiny_world_model(wm_data, use_tactile=False, use_mask=False)
    b2 = b.clone()
    b2[keys.PROXIMITY] = torch.rand_like(b2[keys.PROXIMITY])
    b2[keys.TACTILE] = b2[keys.TACTILE] + 50.0
    torch.testing.assert_close(m.encode(b2), m.encode(b))


def test_tiny_model_overfits_a_tiny_dataset(wm_data):
    torch.manual_seed(0)
    m = tiny_world_model(wm_data)
    batch = wm_data.train_td[:8]
    opt = torch.optim.AdamW(m.parameters(), lr=2e-3)
    hist = []
    for _ in range(200):
        terms, _ = m.losses(batch)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        hist.append({k: v.item() for k, v in terms.items()})

    def avg(k, steps):
        return sum(h[k] for h in steps) / len(steps)

    # the decoder targets are fixed, the latent targets move with the encoder: the decoder
    # terms show the fit best (measured: total / 2.9, contact / 4.8, joints / 12)
    first, last = hist[:1], hist[-10:]
    assert avg("loss", last) < avg("loss", first) / 2.5
    assert avg("contact_bce", last) < avg("contact_bce", first) / 3.5
    assert avg("joint_mse", last) < avg("joint_mse", first) / 8
    assert avg("latent_var", last) > 0.3  # the collapse guard spreads the latents (init: 0.003)
    # the predictor beats copying the last latent (its initial behaviour)
    with torch.no_grad():
        z = m.encode(batch)
        copy = ((z[:, 3:] - z[:, 2:-1]) ** 2).mean(-1).sum(-1).mean().item()
        teacher = m.losses(batch)[0]["teacher"].item()
    assert teacher < copy


def test_checkpoint_round_trip_gives_identical_predictions(wm_checkpoint):
    path, model = wm_checkpoint
    loaded = WorldModel.load(path)  # weights-only deserialisation
    b = synthetic_batch(3, 11, 16, seed=7)
    with torch.no_grad():
        z, z2 = model.encode(b), loaded.encode(b)
        u, u0 = b[keys.ACTION][:, 2:10], b[keys.ACTION][:, :2]
        assert torch.equal(z, z2)
        assert torch.equal(model.rollout(z[:, :3], u, u0), loaded.rollout(z2[:, :3], u, u0))
        assert torch.equal(model.decode_contacts(z), loaded.decode_contacts(z2))
    assert loaded.hparams.action_mean == model.hparams.action_mean is not None
    torch.testing.assert_close(loaded.action_encoder.mean, torch.tensor(model.hparams.action_mean))
    ckpt = torch.load(path, weights_only=True)  # the whole checkpoint is safe to load
    assert ckpt["tactic"]["model"] == "WorldModel"
    slim = slim_checkpoint(path, path.with_name("slim.ckpt"))
    assert slim.stat().st_size < path.stat().st_size
    with torch.no_grad():
        assert torch.equal(WorldModel.load(slim).encode(b), z)


def test_checkpoint_from_another_configuration_is_refused(wm_checkpoint, wm_data):
    path, _ = wm_checkpoint
    with pytest.raises(ValueError, match="vit_dim: checkpoint 32 vs model 64"):
        WorldModel.load(path, vit_dim=64)
    other = tiny_world_model(wm_data, pred_depth=1)
    with pytest.raises(ValueError, match="pred_depth"):
        other.on_load_checkpoint(torch.load(path, weights_only=True))
    with pytest.raises(ValueError, match="holds a WorldModel"):
        DraftWorldModel.load(path)


def test_draft_model_learns_to_imitate_and_round_trips(wm_checkpoint, wm_data, tmp_path):
    path, full = wm_checkpoint
    torch.manual_seed(0)
    draft = DraftWorldModel(teacher=str(path), hidden=64, lr=3e-3)
    assert all(not p.requires_grad for p in draft.full.parameters())
    before = draft.losses(wm_data.train_td[:8])["imitation"].item()
    trainer = quiet_trainer(max_steps=30, limit_val_batches=1)
    trainer.fit(draft, wm_data)
    after = draft.losses(wm_data.train_td[:8])["imitation"].item()
    assert after < before / 3
    assert torch.equal(draft.full.encoder.backbone.pos, full.encoder.backbone.pos)  # frozen
    assert "val/one_step_err" in trainer.callback_metrics
    ck = tmp_path / "draft.ckpt"
    trainer.save_checkpoint(ck)
    loaded = DraftWorldModel.load(ck)
    draft.eval()
    b = synthetic_batch(2, 11, 16, seed=3)
    with torch.no_grad():
        z = loaded.encode(b)
        u = b[keys.ACTION][:, 2:10]
        assert torch.equal(draft.rollout(z[:, :3], u), loaded.rollout(z[:, :3], u))
        # same weights; a frozen copy may take another kernel path (float rounding only)
        torch.testing.assert_close(
            loaded.full.rollout(z[:, :3], u), full.rollout(z[:, :3], u), rtol=0, atol=1e-5
        )


def test_action_input_path_conditions_the_predictions_without_adaln():
    """With ``action_input`` the actions reach the tokens directly: even with every AdaLN
    modulation zeroed, other actions give other predictions; step, rollout and the all-token
    forward agree."""
    f, enc = _predictor(action_input=True), ActionEncoder(action_dim=4, n_dof=7)
    _randomize(f)
    for blk in f.blocks:
        torch.nn.init.zeros_(blk.ada[1].weight)
        torch.nn.init.zeros_(blk.ada[1].bias)
    torch.nn.init.zeros_(f.final_ada[1].weight)
    z = torch.randn(1, 3, 12).expand(2, -1, -1)
    u = torch.randn(1, 10, 7).repeat(2, 1, 1)
    u[1, 2:] += 1.0
    c = enc(u)
    out = f.rollout(z, c)
    assert (out[0] - out[1]).abs().amax(-1).min() > 1e-4
    torch.testing.assert_close(out, sliding_window_rollout(lambda zz, cc: f(zz, cc)[:, -1], z, c))
    torch.testing.assert_close(f.step(z, c[:, :3]), f(z, c[:, :3])[:, -1])


def test_modality_weights_balance_the_latent_loss():
    from tactic.models.losses import latent_sq_error, modality_weights

    seg = {"a": slice(0, 6), "b": slice(6, 8)}
    w = modality_weights(seg, 8)
    assert float(w.mean()) == pytest.approx(1.0)
    pred, target = torch.zeros(8), torch.zeros(8)
    target[:6] = 1.0  # all error in the wide block: half of the loss, not 6/8
    assert float(latent_sq_error(pred, target, w)) == pytest.approx(0.5)
    assert float(latent_sq_error(pred, target)) == pytest.approx(0.75)
    m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=7, n_taxels=22, modality_balance=True)
    segs = m.encoder.segments()
    assert sum(len(range(m.latent_dim)[s]) for s in segs.values()) == m.latent_dim
    for s in segs.values():  # each block's weights sum to d_z / M
        assert float(m.latent_weight[s].sum()) == pytest.approx(m.latent_dim / len(segs))


def test_goal_scale_fit_recovers_a_known_factor_and_reads_episodes():
    from tactic.models.goal_scale import episode_pairs, fit_goal_scale

    d2 = torch.rand(500) * 0.2
    fit = fit_goal_scale(4.0 * d2 + 0.01 * torch.randn(500), d2)
    assert fit["alpha"] == pytest.approx(4.0, rel=0.02) and fit["r2"] > 0.99
    assert fit["spearman"] > 0.95
    with pytest.raises(ValueError, match="two frame pairs"):
        fit_goal_scale(torch.zeros(3), torch.zeros(3))
    m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=7, n_taxels=22).eval()
    ep = synthetic_batch(1, 12, image_size=16)[0]
    ep.set(keys.EE_POS, torch.randn(12, 3))
    lat, ee = episode_pairs(m, [ep], pairs_per_episode=30)
    z = m.encode(ep)
    p = ep.get(keys.EE_POS)
    # every pair is a pair of distinct frames of the episode, with its true distances
    sq = (z[:, None] - z[None]).square().mean(-1)
    pe = (p[:, None] - p[None]).square().sum(-1)
    hits = [((sq - a).abs() < 1e-5) & ((pe - b).abs() < 1e-6) for a, b in zip(lat, ee, strict=True)]
    assert all(bool((h & ~torch.eye(12, dtype=torch.bool)).any()) for h in hits)


def test_raw_proprio_features_enter_the_latent_unchanged():
    from tactic.models.encoders import ProprioEncoder

    enc = ProprioEncoder(out_dim=8, n_dof=7, qd_std=[2.0] * 7, raw=True)
    q, qd = torch.randn(5, 7), torch.randn(5, 7)
    out = enc(q, qd)
    assert out.shape == (5, 8 + 21) and enc.out_dim == 29
    torch.testing.assert_close(out[:, 8:], torch.cat([q.sin(), q.cos(), qd / 2.0], -1))
    m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=7, n_taxels=22, proprio_raw=True)
    assert m.latent_dim == 96 + 21
    seg = m.encoder.segments()["proprio"]
    assert len(range(m.latent_dim)[seg]) == 24 + 21


def test_block_norm_normalises_every_modality_block_per_sample():
    m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=7, n_taxels=22, block_norm=True).eval()
    z = m.encode(synthetic_batch(2, 3, image_size=16)).flatten(0, 1)  # (6, d_z)
    for s in m.encoder.segments().values():
        blk = z[:, s]
        torch.testing.assert_close(blk.mean(-1), torch.zeros(6), atol=1e-5, rtol=0)
        torch.testing.assert_close(blk.var(-1, unbiased=False), torch.ones(6), atol=1e-2, rtol=0)
