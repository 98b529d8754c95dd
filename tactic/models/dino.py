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

Preprocessing is :func:`tactic.models.patch_encoder.preprocess_frames` (torch only: torchvision
does not import here; loading, freezing and batched encoding are
:class:`~tactic.models.patch_encoder.FrozenPatchEncoder`'s): resize the shortest edge to
``crop / crop_fraction``, centre crop, ImageNet normalisation. ``Dinov2ImageProcessor`` resizes
the shortest edge to 256 and crops 224, the same 224 / 256 fraction, but with bicubic resampling
where ours is bilinear with antialiasing.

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

from torch import Tensor

from tactic.models.patch_encoder import PROCESSOR_CROP_FRACTION, FrozenPatchEncoder, load_hf_model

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


class DinoEncoder(FrozenPatchEncoder):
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
        self.model = load_hf_model(tf.Dinov2Model, tf.Dinov2Config, path, config, seed,
                                   name="DINOv2", help_text=DINOV2_HELP, drop=_DERIVED)  # fmt: skip
        c = self.model.config
        self._finish(int(crop_size or c.image_size), int(c.patch_size), int(c.hidden_size),
                     freeze, normalize, crop_fraction)  # fmt: skip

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

    def tokens(self, frames: Tensor) -> Tensor:
        """Normalised frames (N, 3, crop, crop) -> patch tokens (N, P, d), the CLS token
        dropped."""
        return self.model(pixel_values=frames).last_hidden_state[:, 1:]
