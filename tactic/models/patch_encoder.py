"""Frozen pretrained image encoders that turn RGB frames into patch tokens.

The pretrained world models of this package (V-JEPA 2-AC on Tabletop Reach, DINO-WM on
Granular) read each frame through a Hugging Face vision transformer that stays frozen:
:class:`~tactic.models.vjepa.VJEPA2Encoder` and :class:`~tactic.models.dino.DinoEncoder`.
What they share lives here: the loading rule (released weights from a local folder in Hugging
Face format, nothing downloaded; or the architecture from a configuration dict at a seeded
random initialisation), the preprocessing (:func:`preprocess_frames`, torch only, because the
transformers image and video processors need torchvision, which does not import next to the
CPU build of torch this project pins), the freezing and the batched :meth:`encode`.

A subclass sets its backbone and patch grid in ``__init__`` through :meth:`_finish` and says
how a batch of normalised frames becomes tokens (:meth:`tokens`).

Examples:
    >>> import torch
    >>> from tactic.models.patch_encoder import preprocess_frames
    >>> rgb = torch.randint(0, 256, (5, 48, 64, 3), dtype=torch.uint8)
    >>> preprocess_frames(rgb, 32).shape        # (T, 3, crop, crop)
    torch.Size([5, 3, 32, 32])
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tactic.models.encoders import IMAGENET_MEAN, IMAGENET_STD

# the processors' resize-then-crop ratio (VJEPA2VideoProcessor resizes the shortest edge to
# crop * 256 / 224; Dinov2ImageProcessor resizes to 256 and crops 224)
PROCESSOR_CROP_FRACTION = 224 / 256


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
    """RGB frames -> a pretrained encoder's normalised input, batched over leading dims.

    The processors' recipe: resize the shortest edge to ``crop_size / crop_fraction`` (bilinear
    with antialiasing), centre crop to ``crop_size``, scale to [0, 1], normalise with the
    ImageNet mean and std.

    Args:
        rgb: (..., H, W, 3) uint8 frames (any size; they are resized).
        crop_size: px, the model's input size.
        crop_fraction: the crop's share of the resized shortest edge; the processors'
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


def load_hf_model(
    model_cls: type,
    config_cls: type,
    path: str | Path | None,
    config: dict | None,
    seed: int,
    *,
    name: str,
    help_text: str,
    drop: set[str] | frozenset[str] = frozenset({"transformers_version"}),
) -> nn.Module:
    """A transformers model from a local weights folder, or from a configuration dict.

    Args:
        model_cls, config_cls: e.g. ``transformers.Dinov2Model`` and ``Dinov2Config``.
        path: a folder in Hugging Face format (``config.json`` + ``model.safetensors``),
            loaded with ``local_files_only`` (nothing is downloaded); a folder without
            ``config.json`` is an error, even with ``config`` given (no silent random weights).
        config: the configuration as a dict, used when ``path`` is None; the model is then
            initialised at random with ``seed`` (the global torch RNG is left untouched).
        name: the model's name in error messages. help_text: where to get the weights.
        drop: configuration entries that are bookkeeping, not architecture inputs.

    Returns:
        The model in float32.
    """
    p = Path(path).expanduser() if path is not None else None
    if p is not None and (p / "config.json").is_file():
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        return model_cls.from_pretrained(str(p), local_files_only=True).float()
    if p is not None:  # a named folder must hold the weights: never fall back to random ones
        raise FileNotFoundError(f"no {name} checkpoint at {p} (config.json missing). {help_text}")
    if config is not None:
        cfg = {k: v for k, v in config.items() if k not in drop}
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return model_cls(config_cls(**cfg)).float()
    raise ValueError(f"the {name} encoder needs a weights folder (path) or a config. {help_text}")


class FrozenPatchEncoder(nn.Module):
    """Base of the per-frame patch encoders: uint8 RGB (..., H, W, 3) -> tokens (..., P, d).

    Attributes:
        crop_size, patch_size: px. grid: (h, w) patch grid. tokens_per_frame: h w. dim: the
            token width. freeze: no gradients, the backbone always in eval mode. normalize:
            layer-normalise each output token over its features (no affine).
            crop_fraction: see :func:`preprocess_frames`.
    """

    #: the attribute that holds the transformers module (its name is part of the state dict)
    backbone_attr: str = "model"

    def _finish(
        self, crop_size: int, patch_size: int, dim: int, freeze: bool, normalize: bool,
        crop_fraction: float,
    ) -> None:  # fmt: skip
        """Set the grid and flags once the backbone is in place; freeze it if asked."""
        if crop_size % patch_size:
            raise ValueError(f"crop_size {crop_size} is not a multiple of the patch size "
                             f"{patch_size}")  # fmt: skip
        self.crop_size, self.patch_size = int(crop_size), int(patch_size)
        g = self.crop_size // self.patch_size
        self.grid = (g, g)
        self.tokens_per_frame = g * g
        self.dim = int(dim)
        self.freeze, self.normalize, self.crop_fraction = freeze, normalize, float(crop_fraction)
        if freeze:
            self.backbone.requires_grad_(False)
            self.backbone.eval()

    @property
    def backbone(self) -> nn.Module:
        return getattr(self, self.backbone_attr)

    def tokens(self, frames: Tensor) -> Tensor:
        """Normalised frames (N, 3, crop, crop) -> the backbone's patch tokens (N, P, d)."""
        raise NotImplementedError

    def config_dict(self) -> dict[str, Any]:
        """The architecture as plain types: rebuilds this encoder without its weights folder."""
        raise NotImplementedError

    def train(self, mode: bool = True) -> FrozenPatchEncoder:
        super().train(mode)
        if self.freeze:
            self.backbone.eval()  # a frozen encoder never switches to train mode
        return self

    def forward(self, frames: Tensor) -> Tensor:
        """Normalised frames (N, 3, crop, crop) -> patch tokens (N, P, d), layer-normalised
        per token when ``normalize``."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            h = self.tokens(frames)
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
        device = next(self.backbone.parameters()).device
        x = preprocess_frames(rgb.to(device), self.crop_size, self.crop_fraction)
        x = x.reshape(-1, *x.shape[-3:])
        out = [self(x[i : i + chunk]) for i in range(0, len(x), chunk)]
        z = torch.cat(out) if out else x.new_zeros(0, self.tokens_per_frame, self.dim)
        return z.reshape(*lead, self.tokens_per_frame, self.dim)
