"""The V-JEPA 2 video encoder (Assran et al., 2025) as a frozen per-frame image encoder.

:class:`VJEPA2Encoder` wraps the encoder of Hugging Face ``transformers.VJEPA2Model``. It loads
the released weights from a local folder in Hugging Face format (``from_pretrained`` with
``local_files_only``: nothing is downloaded), or builds the architecture from a configuration
dict with a seeded random initialisation (the small CPU encoder, and what rebuilds a
predictor checkpoint's encoder before its stored weights are loaded).

Frames are encoded one at a time, as V-JEPA 2-AC does: a single image is a one-frame clip
that the encoder's tubelet embedding repeats to its tubelet size, giving
``(crop / patch)^2`` patch tokens of width ``hidden_size`` per frame.

Preprocessing is :func:`~tactic.models.patch_encoder.preprocess_frames` (torch only, because
``transformers.VJEPA2VideoProcessor`` needs torchvision, which does not import next to the
CPU build of torch this project pins): the processor's recipe (resize the shortest edge to
``crop * 256 / 224``, bilinear with antialiasing; centre crop; ImageNet normalisation), with
the frames then laid out as the model's video tensor ``(B, T, 3, crop, crop)``. Loading,
freezing and batched encoding are :class:`~tactic.models.patch_encoder.FrozenPatchEncoder`'s.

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

from torch import Tensor

from tactic.models.patch_encoder import (  # noqa: F401  (re-exported: the public names)
    PROCESSOR_CROP_FRACTION,
    FrozenPatchEncoder,
    center_crop,
    load_hf_model,
    preprocess_frames,
    resize_shortest_edge,
)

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


def frames_to_video(frames: Tensor) -> Tensor:
    """Independent frames (N, 3, h, w) -> N one-frame clips in the model's video layout
    ``(B, T, C, H, W)`` = (N, 1, 3, h, w) (the encoder repeats a frame to its tubelet)."""
    return frames.unsqueeze(1)


class VJEPA2Encoder(FrozenPatchEncoder):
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

    backbone_attr = "encoder"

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
        model = load_hf_model(tf.VJEPA2Model, tf.VJEPA2Config, path, config, seed,
                              name="V-JEPA 2", help_text=VJEPA2_HELP)  # fmt: skip
        # the masked-video predictor of VJEPA2Model is not used: keep the encoder only
        self.config = model.config
        self.encoder = model.encoder
        del model
        c = self.config
        self._finish(int(c.crop_size), int(c.patch_size), int(c.hidden_size), freeze, normalize,
                     crop_fraction)  # fmt: skip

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

    def tokens(self, frames: Tensor) -> Tensor:
        """Normalised frames (N, 3, crop, crop) -> tokens (N, P, d): each frame a one-frame
        clip, which the tubelet embedding repeats to its tubelet size (so ``forward`` takes
        frames, not clips)."""
        if frames.dim() != 4:
            raise ValueError(f"expected frames (N, 3, crop, crop), got {tuple(frames.shape)}; "
                             "a clip (B, T, 3, crop, crop) is encoded frame by frame: "
                             "pass clip.flatten(0, 1)")  # fmt: skip
        return self.encoder(pixel_values_videos=frames_to_video(frames)).last_hidden_state
