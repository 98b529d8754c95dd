"""The DINO-WM-style world model: the DINOv2 encoder's loading, the frame-causal predictor
with added action/state embeddings, its training on particle-carrying windows, the particle
readout and its Chamfer scoring."""

import pytest
import torch

pytest.importorskip("transformers")

from tactic import keys  # noqa: E402
from tactic.eval.metrics import chamfer_distance, chamfer_distance_np  # noqa: E402
from tactic.models.dino import DinoEncoder  # noqa: E402
from tactic.models.dino_wm import ParticleReadout  # noqa: E402
from tactic.models.vjepa_ac import ACPredictor  # noqa: E402
from tactic.testing.models import granular_window_batch as window_batch  # noqa: E402
from tactic.testing.models import tiny_dino_wm  # noqa: E402


def test_encoder_save_load_round_trip(tmp_path):
    enc = DinoEncoder(config=dict(DinoEncoder.TINY), seed=3)
    assert enc.grid == (4, 4) and enc.tokens_per_frame == 16 and enc.dim == 32
    rgb = torch.randint(0, 256, (3, 40, 56, 3), dtype=torch.uint8)
    z = enc.encode(rgb)
    assert z.shape == (3, 16, 32) and torch.isfinite(z).all()
    enc.model.save_pretrained(tmp_path / "dino")  # a folder in Hugging Face format
    assert torch.equal(DinoEncoder(tmp_path / "dino").encode(rgb), z)
    # the architecture rebuilt without the folder, at the same seeded initialisation
    assert torch.equal(DinoEncoder(config=enc.config_dict(), seed=3).encode(rgb), z)
    assert not torch.equal(DinoEncoder(config=dict(DinoEncoder.TINY), seed=4).encode(rgb), z)
    assert not any(p.requires_grad for p in enc.parameters())
    assert not enc.train().model.training  # frozen: stays in eval mode
    # layer-normalised tokens (no affine): zero mean, unit variance per token
    assert torch.allclose(z.mean(-1), torch.zeros(3, 16), atol=1e-5)
    with pytest.raises(FileNotFoundError, match="dinov2-small"):
        DinoEncoder(tmp_path / "missing")
    with pytest.raises(ValueError, match="weights folder"):
        DinoEncoder()


def test_predictor_is_frame_causal_with_added_conditioning():
    torch.manual_seed(0)
    m = tiny_dino_wm().eval()
    assert m.predictor.cond == "add" and m.predictor.n_cond == 0  # no action/state tokens
    z = torch.randn(2, 4, m.tokens_per_frame, m.latent_dim)
    a, q = torch.randn(2, 4, 7), torch.randn(2, 4, 7)
    with torch.no_grad():
        out = m.predict(z, a, q)
        a2 = a.clone()
        a2[:, 2] += 1.0  # frame 2's action changes
        out2 = m.predict(z, a2, q)
        z2 = z.clone()
        z2[:, 3] += 1.0  # frame 3's tokens change
        out3 = m.predict(z2, a, q)
    assert out.shape == z.shape
    assert torch.allclose(out[:, :2], out2[:, :2], atol=1e-6)  # earlier frames untouched
    assert not torch.allclose(out[:, 2], out2[:, 2], atol=1e-4)  # the action enters its frame
    assert torch.allclose(out[:, :3], out3[:, :3], atol=1e-6)
    # the cached rollout equals re-running the whole sequence
    u = torch.randn(3, 3, 7)
    qf = torch.randn(3, 3, 7)
    with torch.no_grad():
        fast = m.rollout(z[:1, :2], q[:1, :2], a[:1, :1], u, qf)
        slow = m.rollout(z[:1, :2], q[:1, :2], a[:1, :1], u, qf, use_cache=False)
    assert torch.allclose(fast, slow, atol=1e-5)
    with pytest.raises(ValueError, match="cond"):
        ACPredictor(8, (2, 2), 7, 14, 12, 1, 2, cond="concat")


def test_training_lowers_the_loss_and_logs_the_chamfer_terms():
    torch.manual_seed(0)
    m = tiny_dino_wm()
    batch = window_batch()
    opt = m.configure_optimizers()  # AdamW on the predictor and the readout
    trainable = {id(p) for g in opt.param_groups for p in g["params"]}
    assert not any(id(p) in trainable for p in m.encoder.parameters())
    first = None
    for _ in range(25):
        terms = m.losses(batch)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        first = first if first is not None else {k: float(v) for k, v in terms.items()}
    last = {k: float(v) for k, v in m.losses(batch).items()}
    assert last["loss"] < first["loss"]
    assert last["particle_chamfer"] < first["particle_chamfer"]
    assert last["teacher"] < first["teacher"]
    with torch.no_grad():
        val = m.losses(batch, horizon=m.window_frames)
    for k in ("rollout_chamfer", "copy_chamfer", "particle_chamfer", "rollout_rel"):
        assert torch.isfinite(val[k])
    with pytest.raises(KeyError, match="particle"):
        m.losses(batch.exclude(keys.PARTICLES))


def test_readout_shapes_box_and_chamfer():
    torch.manual_seed(0)
    r = ParticleReadout(32, 16, n_points=10, dim=16, heads=2, center=(0.5, 0.1),
                        extent=(0.2, 0.3), height=0.01)  # fmt: skip
    z = torch.randn(4, 3, 16, 32)
    p = r(z)
    assert p.shape == (4, 3, 10, 3)
    assert ((p[..., 0] - 0.5).abs() <= 0.2).all() and ((p[..., 1] - 0.1).abs() <= 0.3).all()
    assert torch.all(p[..., 2] == 0.01)
    # a perfect prediction scores 0; others agree with the NumPy brute force
    flat = p.detach().flatten(0, 1)
    assert torch.all(chamfer_distance(flat, flat) == 0)
    m = tiny_dino_wm().eval()
    zz = torch.randn(2, m.tokens_per_frame, m.latent_dim)
    with torch.no_grad():
        pred = m.particles(zz)
        assert pred.shape == (2, 8, 3)
        assert float(m.readout_chamfer(zz, pred)) == 0.0
        truth = pred + torch.tensor([0.03, 0.0, 0.0])
        got = float(m.readout_chamfer(zz, truth))
    want = sum(chamfer_distance_np(pred[i].numpy(), truth[i].numpy()) for i in range(2)) / 2
    assert got == pytest.approx(want, rel=1e-5)
