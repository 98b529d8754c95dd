"""DINOv2 (Oquab et al., 2024) as a frozen per-frame patch encoder, the encoder of DINO-WM.

:class:`DinoEncoder` wraps Hugging Face ``transformers.Dinov2Model``. It loads released
weights from a local folder in Hugging Face format (``from_pretrained`` with
``local_files_only``: nothing is downloaded; DINO-WM uses ``facebook/dinov2-small``, a ViT-S/14
at 224 px, 16 x 16 patches of width 384), or builds the architecture from a configuration dict
with a seeded random initialisation (the tiny encoder of the tests, the CPU encoder of
``configs/granular/dino_wm_cpu.yaml``, and what rebuilds a world-model checkpoint's encoder
before its stored weights are loaded).

The patch tokens are the model's ``last_hidden_state`` without the CLS token (DINOv2's final
layer norm applied, as DINO-WM reads them), ``(crop / patch)^2`` tokens per frame in row-major
patch order. The interface is :class:`~tactic.models.vjepa.VJEPA2Encoder`'s (``encode``,
``grid``, ``tokens_per_frame``, ``dim``, ``config_dict``), so the block-causal predictor of
:mod:`tactic.models.vjepa_ac` runs on either encoder.

Preprocessing is :func:`tactic.models.vjepa.preprocess_frames` (torch only: torchvision does not
import here): resize the shortest edge to ``crop / crop_fraction``, centre crop, ImageNet
normalisation. ``Dinov2ImageProcessor`` resizes the shortest edge to 256 and crops 224, the same
224 / 256 fraction, but with bicubic resampling where ours is bilinear with antialiasing.

Examples:
    >>> import torch
    >>> from tactic.models.dino import DinoEncoder
    >>> enc = DinoEncoder(config=dict(DinoEncoder.TINY))
    >>> rgb = torch.randint(0, 256, (2, 3, 40, 48, 3), dtype=torch.uint8)  # (B, T, H, W, 3)
    >>> enc.encode(rgb).shape                      # (B, T, P, d): P = (32 / 8)^2 patches
    torch.Size([2, 3, 16, 32])
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from tactic.models.vjepa import PROCESSOR_CROP_FRACTION, preprocess_frames

DINOV2_HF_IDS = (
    "facebook/dinov2-small",  # DINO-WM's encoder: ViT-S/14, width 384
    "facebook/dinov2-base",
    "facebook/dinov2-large",
    "facebook/dinov2-giant",
)
DINOV2_HELP = (
    "Put a DINOv2 checkpoint there in Hugging Face format (a folder with config.json and "
    "model.safetensors), e.g. `hf download facebook/dinov2-small --local-dir <folder>` on a "
    "machine with network access, then copy the folder here and pass it as encoder_path "
    "(docs/pretrained.md)."
)
# computed from num_hidden_layers (backbone bookkeeping), not architecture inputs
_DERIVED = {"stage_names", "out_features", "out_indices", "transformers_version"}


def import_dinov2():
    """The ``transformers`` module, with a message saying what to install when it cannot give
    ``Dinov2Model``."""
    try:
        import transformers
    except ImportError as e:
        raise ImportError(
            "the DINOv2 encoder needs Hugging Face transformers: `pip install 'tactic[vjepa2]'` "
            "(or `pip install transformers`)"
        ) from e
    if not hasattr(transformers, "Dinov2Model"):
        raise ImportError(f"transformers {transformers.__version__} has no Dinov2Model")
    return transformers


class DinoEncoder(nn.Module):
    """DINOv2 applied to single frames: uint8 RGB -> patch tokens (no CLS token).

    Args:
        path: a local folder in Hugging Face format (``config.json`` + ``model.safetensors``,
            the layout of ``facebook/dinov2-small``); None: build from ``config``.
        config: a ``Dinov2Config`` as a dict; used when ``path`` is None (the architecture
            is then initialised at random, seeded).
        seed: seed of that random initialisation (the global torch RNG is left untouched).
        freeze: no gradients, always in eval mode.
        normalize: layer-normalise each output token over its features (no affine) on top
            of DINOv2's own final norm, so latent distances are on the scale of
            :class:`~tactic.models.vjepa.VJEPA2Encoder`'s (order 1).
        crop_fraction: see :func:`~tactic.models.vjepa.preprocess_frames`.
        crop_size: px, the input size (default: the configuration's ``image_size``; DINOv2
            interpolates its position embeddings to other multiples of the patch size).

    Attributes:
        crop_size, patch_size: px. grid: (h, w) patch grid. tokens_per_frame: h w. dim: the
            token width (``hidden_size``).
    """

    # a tiny configuration for tests and docs: 32 px, 4 x 4 patches of width 32, one layer
    TINY: dict = dict(
        image_size=32, patch_size=8, hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
        mlp_ratio=2,
    )  # fmt: skip
    # the CPU encoder of configs/granular/: 64 px (the dataset's images), 8 x 8 patches of
    # width 96, 4 layers; frozen at its seeded random initialisation (docs/pretrained.md)
    SMALL: dict = dict(
        image_size=64, patch_size=8, hidden_size=96, num_hidden_layers=4, num_attention_heads=4,
        mlp_ratio=4,
    )  # fmt: skip

    def __init__(
        self,
        path: str | Path | None = None,
        config: dict | None = None,
        seed: int = 0,
        freeze: bool = True,
        normalize: bool = True,
        crop_fraction: float = PROCESSOR_CROP_FRACTION,
        crop_size: int | None = None,
    ) -> None:
        super().__init__()
        tf = import_dinov2()
        p = Path(path).expanduser() if path is not None else None
        if p is not None and (p / "config.json").is_file():
            tf.utils.logging.disable_progress_bar()
            model = tf.Dinov2Model.from_pretrained(str(p), local_files_only=True).float()
        elif p is not None:
            raise FileNotFoundError(f"no DINOv2 checkpoint at {p} (config.json missing). "
                                    f"{DINOV2_HELP}")  # fmt: skip
        elif config is not None:
            cfg = {k: v for k, v in config.items() if k not in _DERIVED}
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                model = tf.Dinov2Model(tf.Dinov2Config(**cfg)).float()
        else:
            raise ValueError(f"DinoEncoder needs a weights folder (path) or a config. "
                             f"{DINOV2_HELP}")  # fmt: skip
        self.model = model
        c = model.config
        self.patch_size = int(c.patch_size)
        self.crop_size = int(crop_size or c.image_size)
        if self.crop_size % self.patch_size:
            raise ValueError(f"crop_size {self.crop_size} is not a multiple of the patch size "
                             f"{self.patch_size}")  # fmt: skip
        g = self.crop_size // self.patch_size
        self.grid = (g, g)
        self.tokens_per_frame = g * g
        self.dim = int(c.hidden_size)
        self.freeze, self.normalize, self.crop_fraction = freeze, normalize, float(crop_fraction)
        if freeze:
            self.model.requires_grad_(False)
            self.model.eval()

    @property
    def config(self):
        return self.model.config

    def config_dict(self) -> dict[str, Any]:
        """The architecture as plain types: the ``Dinov2Config`` entries that differ from a
        generic transformers configuration; rebuilds this encoder without its folder."""
        tf = import_dinov2()
        common = tf.PretrainedConfig().to_dict()
        d = self.model.config.to_dict()
        return {k: v for k, v in d.items()
                if k not in _DERIVED and (k not in common or k == "layer_norm_eps")
                and k not in ("model_type", "_name_or_path")}  # fmt: skip

    def train(self, mode: bool = True) -> DinoEncoder:
        super().train(mode)
        if self.freeze:
            self.model.eval()  # a frozen encoder never switches to train mode
        return self

    def forward(self, pixel_values: Tensor) -> Tensor:
        """Normalised images (N, 3, crop, crop) -> patch tokens (N, P, d)."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            h = self.model(pixel_values=pixel_values).last_hidden_state[:, 1:]  # drop CLS
        return F.layer_norm(h, (h.shape[-1],)) if self.normalize else h

    def encode(self, rgb: Tensor, chunk: int = 256) -> Tensor:
        """Frames -> per-frame patch tokens.

        Args:
            rgb: (..., H, W, 3) uint8 frames.
            chunk: frames per encoder call (bounds the memory of long batches).

        Returns:
            (..., P, d) float32 tokens, P = :attr:`tokens_per_frame` in row-major patch order.
        """
        lead = rgb.shape[:-3]
        device = next(self.model.parameters()).device
        x = preprocess_frames(rgb.to(device), self.crop_size, self.crop_fraction)
        x = x.reshape(-1, *x.shape[-3:])
        out = [self(x[i : i + chunk]) for i in range(0, len(x), chunk)]
        z = torch.cat(out) if out else x.new_zeros(0, self.tokens_per_frame, self.dim)
        return z.reshape(*lead, self.tokens_per_frame, self.dim)
