"""The V-JEPA 2 video encoder (Assran et al., 2025) as a frozen per-frame image encoder.

:class:`VJEPA2Encoder` wraps the encoder of Hugging Face ``transformers.VJEPA2Model``. It loads
the released weights from a local folder in Hugging Face format (``from_pretrained`` with
``local_files_only``: nothing is downloaded), or builds the architecture from a configuration
dict with a seeded random initialisation (the small CPU encoder, and what rebuilds a
predictor checkpoint's encoder before its stored weights are loaded).

Frames are encoded one at a time, as V-JEPA 2-AC does: a single image is a one-frame clip
that the encoder's tubelet embedding repeats to its tubelet size, giving
``(crop / patch)^2`` patch tokens of width ``hidden_size`` per frame.

Preprocessing is done here in torch (:func:`preprocess_frames`), because
``transformers.VJEPA2VideoProcessor`` needs torchvision, which does not import next to the
CPU build of torch this project pins. It is the processor's recipe: resize the shortest edge
to ``crop / crop_fraction`` (the processor's ``crop * 256 / 224``, bilinear with
antialiasing), centre crop to ``crop``, scale to [0, 1], normalise with the ImageNet mean and
std, and lay the frames out as the model's video tensor ``(B, T, 3, crop, crop)``.

Examples:
    >>> import torch
    >>> from tactic.models.vjepa import VJEPA2Encoder, preprocess_frames
    >>> enc = VJEPA2Encoder(config=dict(VJEPA2Encoder.TINY))
    >>> rgb = torch.randint(0, 256, (2, 5, 48, 64, 3), dtype=torch.uint8)  # (B, T, H, W, 3)
    >>> enc.encode(rgb).shape                      # (B, T, P, d): P = (32 / 16)^2 patches
    torch.Size([2, 5, 4, 32])
    >>> preprocess_frames(rgb[0], 32).shape        # (T, 3, crop, crop)
    torch.Size([5, 3, 32, 32])
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tactic.models.encoders import IMAGENET_MEAN, IMAGENET_STD

log = logging.getLogger(__name__)

# the released V-JEPA 2 encoders in transformers format (V-JEPA 2-AC plans with the ViT-g at
# 256 px, kept frozen: its encoder is the vitg-fpc64-256 one)
VJEPA2_HF_IDS = (
    "facebook/vjepa2-vitl-fpc64-256",
    "facebook/vjepa2-vith-fpc64-256",
    "facebook/vjepa2-vitg-fpc64-256",
    "facebook/vjepa2-vitg-fpc64-384",
)
VJEPA2_HELP = (
    "Put a V-JEPA 2 checkpoint there in Hugging Face format (a folder with config.json and "
    "model.safetensors), e.g. `hf download facebook/vjepa2-vitg-fpc64-256 --local-dir <folder>` "
    "on a machine with network access, then copy the folder here and pass it as encoder_path. "
    "Loading needs transformers>=4.53 (`pip install 'tactic[vjepa2]'`); see docs/pretrained.md."
)
# the processor's resize-then-crop ratio (VJEPA2VideoProcessor: shortest edge crop * 256 / 224)
PROCESSOR_CROP_FRACTION = 224 / 256


def import_vjepa2():
    """The ``transformers`` module, with a message saying what to install when it cannot give
    ``VJEPA2Model``."""
    try:
        import transformers
    except ImportError as e:
        raise ImportError(
            "the V-JEPA 2 encoder needs Hugging Face transformers>=4.53: "
            "`pip install 'tactic[vjepa2]'` (or `pip install transformers`)"
        ) from e
    if not hasattr(transformers, "VJEPA2Model"):
        raise ImportError(
            f"transformers {transformers.__version__} has no VJEPA2Model; upgrade to "
            "transformers>=4.53"
        )
    return transformers


def resize_shortest_edge(x: Tensor, size: int) -> Tensor:
    """Bilinear resize with antialiasing so that the shorter side is ``size`` px.

    The longer side becomes ``int(size * long / short)`` (torchvision's rule), so the aspect
    ratio is kept up to one pixel.

    Args:
        x: (N, C, H, W) float images.

    Returns:
        (N, C, H', W') with ``min(H', W') == size``.
    """
    h, w = x.shape[-2:]
    short, long = (h, w) if h <= w else (w, h)
    new_long = int(size * long / short)
    out = (size, new_long) if h <= w else (new_long, size)
    if out == (h, w):
        return x
    return F.interpolate(x, size=out, mode="bilinear", align_corners=False, antialias=True)


def center_crop(x: Tensor, size: int) -> Tensor:
    """The central ``size`` x ``size`` window of (..., H, W) images (torchvision's offsets:
    ``round((H - size) / 2)``)."""
    h, w = x.shape[-2:]
    if size > h or size > w:
        raise ValueError(f"cannot crop {size} x {size} from {h} x {w} images")
    top, left = int(round((h - size) / 2.0)), int(round((w - size) / 2.0))
    return x[..., top : top + size, left : left + size]


def preprocess_frames(
    rgb: Tensor, crop_size: int, crop_fraction: float = PROCESSOR_CROP_FRACTION
) -> Tensor:
    """RGB frames -> the V-JEPA 2 encoder's normalised input, batched over leading dims.

    Args:
        rgb: (..., H, W, 3) uint8 frames (any size; they are resized).
        crop_size: px, the model's ``crop_size``.
        crop_fraction: the crop's share of the resized shortest edge; the processor's
            ``224 / 256`` by default, 1.0 keeps the whole shorter side.

    Returns:
        (..., 3, crop_size, crop_size) float32, ImageNet-normalised.
    """
    if rgb.dtype != torch.uint8 or rgb.shape[-1] != 3:
        got = f"{tuple(rgb.shape)} {rgb.dtype}"
        raise ValueError(f"expected (..., H, W, 3) uint8 frames, got {got}")
    if not 0 < crop_fraction <= 1:
        raise ValueError(f"crop_fraction must be in (0, 1], got {crop_fraction}")
    lead = rgb.shape[:-3]
    x = rgb.reshape(-1, *rgb.shape[-3:]).permute(0, 3, 1, 2).float() / 255.0  # (N, 3, H, W)
    x = resize_shortest_edge(x, int(crop_size / crop_fraction))
    x = center_crop(x, crop_size)
    mean = x.new_tensor(IMAGENET_MEAN)[:, None, None]
    std = x.new_tensor(IMAGENET_STD)[:, None, None]
    x = (x - mean) / std
    return x.reshape(*lead, 3, crop_size, crop_size)


def frames_to_video(frames: Tensor) -> Tensor:
    """Independent frames (N, 3, h, w) -> N one-frame clips in the model's video layout
    ``(B, T, C, H, W)`` = (N, 1, 3, h, w) (the encoder repeats a frame to its tubelet)."""
    return frames.unsqueeze(1)


class VJEPA2Encoder(nn.Module):
    """The V-JEPA 2 encoder applied to single frames: uint8 RGB -> patch tokens.

    Args:
        path: a local folder in Hugging Face format (``config.json`` + ``model.safetensors``,
            the layout of ``facebook/vjepa2-vitg-fpc64-256``); None: build from ``config``.
        config: a ``VJEPA2Config`` as a dict; used when ``path`` is None or holds no
            ``config.json`` (the architecture is then initialised at random, seeded).
        seed: seed of that random initialisation (the global torch RNG is left untouched).
        freeze: no gradients, always in eval mode.
        normalize: layer-normalise each output token over its features (no affine), as
            V-JEPA 2-AC normalises its encoder's representations before the predictor.
        crop_fraction: see :func:`preprocess_frames`.

    Attributes:
        crop_size, patch_size: px. grid: (h, w) patch grid. tokens_per_frame: h w. dim: the
            token width (``hidden_size``).
    """

    # a tiny configuration for tests and docs: 32 px crops, 2 x 2 patches of width 32
    TINY: dict = dict(
        crop_size=32, patch_size=16, tubelet_size=2, frames_per_clip=2, hidden_size=32,
        num_hidden_layers=1, num_attention_heads=2, mlp_ratio=2.0, pred_hidden_size=16,
        pred_num_hidden_layers=1, pred_num_attention_heads=2, pred_num_mask_tokens=1,
        num_pooler_layers=1,
    )  # fmt: skip
    # the CPU encoder of configs/reach/: 64 px crops (the dataset's images), 4 x 4 patches of
    # width 128, 4 layers; frozen at its seeded random initialisation (docs/pretrained.md)
    SMALL: dict = dict(
        crop_size=64, patch_size=16, tubelet_size=2, frames_per_clip=2, hidden_size=128,
        num_hidden_layers=4, num_attention_heads=4, mlp_ratio=4.0, pred_hidden_size=32,
        pred_num_hidden_layers=1, pred_num_attention_heads=2, pred_num_mask_tokens=1,
        num_pooler_layers=1,
    )  # fmt: skip

    def __init__(
        self,
        path: str | Path | None = None,
        config: dict | None = None,
        seed: int = 0,
        freeze: bool = True,
        normalize: bool = True,
        crop_fraction: float = PROCESSOR_CROP_FRACTION,
    ) -> None:
        super().__init__()
        tf = import_vjepa2()
        p = Path(path).expanduser() if path is not None else None
        if p is not None and (p / "config.json").is_file():
            tf.utils.logging.disable_progress_bar()
            model = tf.VJEPA2Model.from_pretrained(str(p), local_files_only=True).float()
        elif config is not None:
            cfg = {k: v for k, v in config.items() if k != "transformers_version"}
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                model = tf.VJEPA2Model(tf.VJEPA2Config(**cfg)).float()
        elif p is not None:
            raise FileNotFoundError(f"no V-JEPA 2 checkpoint at {p} (config.json missing). "
                                    f"{VJEPA2_HELP}")  # fmt: skip
        else:
            raise ValueError(f"VJEPA2Encoder needs a weights folder (path) or a config. "
                             f"{VJEPA2_HELP}")  # fmt: skip
        # the masked-video predictor of VJEPA2Model is not used: keep the encoder only
        self.config = model.config
        self.encoder = model.encoder
        del model
        c = self.config
        self.crop_size, self.patch_size = int(c.crop_size), int(c.patch_size)
        g = self.crop_size // self.patch_size
        self.grid = (g, g)
        self.tokens_per_frame = g * g
        self.dim = int(c.hidden_size)
        self.freeze, self.normalize, self.crop_fraction = freeze, normalize, float(crop_fraction)
        if freeze:
            self.encoder.requires_grad_(False)
            self.encoder.eval()

    def config_dict(self) -> dict[str, Any]:
        """The architecture as plain types: rebuilds this encoder without its weights folder."""
        import inspect

        tf = import_vjepa2()
        # the V-JEPA 2 configuration's own fields, not those every transformers config has
        params = inspect.signature(tf.VJEPA2Config.__init__).parameters
        common = inspect.signature(tf.PretrainedConfig.__init__).parameters
        keep = {k for k in params if k not in common and k != "self"}
        d = self.config.to_dict()
        return {k: v for k, v in d.items() if k in keep and k != "transformers_version"}

    def train(self, mode: bool = True) -> VJEPA2Encoder:
        super().train(mode)
        if self.freeze:
            self.encoder.eval()  # a frozen encoder never switches to train mode
        return self

    def forward(self, pixel_values_videos: Tensor) -> Tensor:
        """Normalised clips (B, T, 3, crop, crop) -> tokens (B, T' P, d), T' = T / tubelet
        (at least 1); layer-normalised per token when ``normalize``."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            h = self.encoder(pixel_values_videos=pixel_values_videos).last_hidden_state
        return F.layer_norm(h, (h.shape[-1],)) if self.normalize else h

    def encode(self, rgb: Tensor, chunk: int = 256) -> Tensor:
        """Frames -> per-frame patch tokens, each frame encoded on its own.

        Args:
            rgb: (..., H, W, 3) uint8 frames.
            chunk: frames per encoder call (bounds the memory of long batches).

        Returns:
            (..., P, d) float32 tokens, P = :attr:`tokens_per_frame` in row-major patch order.
        """
        lead = rgb.shape[:-3]
        device = next(self.encoder.parameters()).device
        x = preprocess_frames(rgb.to(device), self.crop_size, self.crop_fraction)
        x = x.reshape(-1, *x.shape[-3:])
        out = [self(frames_to_video(x[i : i + chunk])) for i in range(0, len(x), chunk)]
        z = torch.cat(out) if out else x.new_zeros(0, self.tokens_per_frame, self.dim)
        return z.reshape(*lead, self.tokens_per_frame, self.dim)
