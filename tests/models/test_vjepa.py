"""The V-JEPA 2 encoder: the local Hugging Face round trip and the in-project preprocessing
(against PIL's resampling and the processor's crop arithmetic)."""

import numpy as np
import pytest
import torch

pytest.importorskip("transformers")

from tactic.models.encoders import IMAGENET_MEAN, IMAGENET_STD  # noqa: E402
from tactic.models.vjepa import (  # noqa: E402
    PROCESSOR_CROP_FRACTION,
    VJEPA2Encoder,
    center_crop,
    frames_to_video,
    import_vjepa2,
    preprocess_frames,
    resize_shortest_edge,
)
from tactic.testing.models import write_tiny_vjepa2  # noqa: E402


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory):
    return write_tiny_vjepa2(tmp_path_factory.mktemp("vjepa2") / "vjepa2-tiny")


def test_local_folder_round_trip_gives_the_models_own_features(tiny_folder):
    """A random V-JEPA 2 saved with save_pretrained loads through our loader (no network) and
    gives exactly what transformers' own VJEPA2Model gives on the same clip."""
    tf = import_vjepa2()
    ref = tf.VJEPA2Model.from_pretrained(str(tiny_folder), local_files_only=True).eval()
    enc = VJEPA2Encoder(tiny_folder, normalize=False)
    torch.manual_seed(1)
    clip = torch.randn(3, 1, 3, 32, 32)  # (B, T, C, H, W) one-frame clips
    with torch.no_grad():
        want = ref.get_vision_features(clip)
        got = enc(clip[:, 0])  # forward takes frames (N, 3, crop, crop)
    assert got.shape == (3, enc.tokens_per_frame, enc.dim) == (3, 4, 32)
    assert torch.equal(got, want)
    # the full pipeline from uint8 frames is the model applied to our preprocessing
    rgb = torch.randint(0, 256, (2, 40, 56, 3), dtype=torch.uint8)
    x = preprocess_frames(rgb, 32)
    with torch.no_grad():
        want = ref.get_vision_features(frames_to_video(x))
    assert torch.equal(enc.encode(rgb), want)
    # frozen: no gradients, eval mode even after .train()
    assert not any(p.requires_grad for p in enc.parameters())
    assert not enc.train().encoder.training


def test_normalized_tokens_and_rebuild_from_config(tiny_folder):
    enc = VJEPA2Encoder(tiny_folder)
    rgb = torch.randint(0, 256, (4, 32, 32, 3), dtype=torch.uint8)
    z = enc.encode(rgb)
    assert torch.allclose(z.mean(-1), torch.zeros(4, 4), atol=1e-5)  # layer norm, no affine
    assert torch.allclose(z.var(-1, unbiased=False), torch.ones(4, 4), atol=1e-3)
    # the architecture alone (what a predictor checkpoint stores) rebuilds the same module
    again = VJEPA2Encoder(config=enc.config_dict())
    again.load_state_dict(enc.state_dict())
    assert torch.equal(again.encode(rgb), z)
    assert enc.config_dict()["hidden_size"] == 32 and "architectures" not in enc.config_dict()
    # a seeded random initialisation is reproducible and leaves the global RNG alone
    state = torch.random.get_rng_state()
    a = VJEPA2Encoder(config=dict(VJEPA2Encoder.TINY), seed=3)
    assert torch.equal(torch.random.get_rng_state(), state)
    b = VJEPA2Encoder(config=dict(VJEPA2Encoder.TINY), seed=3)
    c = VJEPA2Encoder(config=dict(VJEPA2Encoder.TINY), seed=4)
    assert torch.equal(a.encode(rgb), b.encode(rgb))
    assert not torch.equal(a.encode(rgb), c.encode(rgb))


def test_missing_folder_says_what_to_download(tmp_path):
    with pytest.raises(FileNotFoundError, match="vjepa2-vitg-fpc64-256"):
        VJEPA2Encoder(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="weights folder"):
        VJEPA2Encoder()
    # a named folder without weights is an error even beside a config: no silent random init
    from tactic.models.dino import DinoEncoder

    for cls in (VJEPA2Encoder, DinoEncoder):
        with pytest.raises(FileNotFoundError, match="config.json missing"):
            cls(tmp_path / "nowhere", config=dict(cls.TINY))


def test_forward_takes_frames_not_clips(tiny_folder):
    enc = VJEPA2Encoder(tiny_folder)
    with pytest.raises(ValueError, match=r"clip.flatten\(0, 1\)"):
        enc(torch.zeros(2, 1, 3, 32, 32))


def _pil_resize(img: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of an (H, W, 3) float image by PIL, channel by channel (mode F)."""
    from PIL import Image

    h, w = size_hw
    chans = [np.asarray(Image.fromarray(img[..., c], mode="F").resize((w, h), Image.BILINEAR))
             for c in range(3)]  # fmt: skip
    return np.stack(chans, -1)


@pytest.mark.parametrize("shape,size", [((48, 64), 36), ((64, 64), 73), ((30, 20), 50)])
def test_resize_matches_pil_bilinear(shape, size):
    """Down- and upsampling, antialiased, against PIL (the reference torchvision follows)."""
    rng = np.random.default_rng(0)
    img = rng.random((*shape, 3), dtype=np.float32)
    x = torch.from_numpy(img).permute(2, 0, 1)[None]
    out = resize_shortest_edge(x, size)[0].permute(1, 2, 0).numpy()
    h, w = shape
    short, long = min(h, w), max(h, w)
    new = (size, int(size * long / short)) if h <= w else (int(size * long / short), size)
    assert out.shape[:2] == new
    np.testing.assert_allclose(out, _pil_resize(img, new), atol=2e-3)


def test_processor_recipe_step_by_step():
    """Shortest edge to crop * 256 / 224, centre crop, /255, ImageNet mean/std, (..., 3, c, c)."""
    rgb = torch.randint(0, 256, (2, 3, 60, 80, 3), dtype=torch.uint8)
    crop = 32
    out = preprocess_frames(rgb, crop)
    assert out.shape == (2, 3, 3, crop, crop) and out.dtype == torch.float32
    resized = int(crop / PROCESSOR_CROP_FRACTION)
    assert resized == int(crop * 256 / 224)  # the processor's rule
    x = rgb.reshape(-1, 60, 80, 3).permute(0, 3, 1, 2).float() / 255
    x = resize_shortest_edge(x, resized)
    assert x.shape[-2:] == (resized, int(resized * 80 / 60))
    top, left = round((x.shape[-2] - crop) / 2), round((x.shape[-1] - crop) / 2)
    x = x[..., top : top + crop, left : left + crop]
    mean = torch.tensor(IMAGENET_MEAN)[:, None, None]
    std = torch.tensor(IMAGENET_STD)[:, None, None]
    torch.testing.assert_close(out.reshape(-1, 3, crop, crop), (x - mean) / std)
    # crop_fraction 1 keeps the whole shorter side of a square image unchanged
    sq = torch.randint(0, 256, (32, 32, 3), dtype=torch.uint8)
    full = preprocess_frames(sq, 32, crop_fraction=1.0)
    torch.testing.assert_close(full, (sq.permute(2, 0, 1).float() / 255 - mean) / std)


def test_center_crop_offsets_and_errors():
    x = torch.arange(7 * 9).reshape(1, 7, 9)
    c = center_crop(x, 4)
    assert c[0, 0, 0] == x[0, 2, 2] and c.shape == (1, 4, 4)  # round(1.5) = 2, round(2.5) = 2
    with pytest.raises(ValueError, match="cannot crop"):
        center_crop(x, 8)
    with pytest.raises(ValueError, match="uint8"):
        preprocess_frames(torch.zeros(4, 4, 3), 4)
