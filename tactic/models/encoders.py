"""C1: modality encoders that map a contact-centric observation o_t^cc to one latent z_t.

``z_t = concat(vision(rgb), vision(depth), vision(mask), taxels(f), proprio(q, qd))``, with one
vision backbone shared by the three images and run in a single batched forward pass (paper,
"Encoding multimodal observations" and Appendix B2). Vision backbones are registered by name
in :data:`BACKBONES` and sit behind one interface (``forward(images (N, 3, H, W)) -> (N,
out_dim)``):

* ``vit`` -> :class:`SmallViT`: a small ViT trained from scratch, sized for this CPU.
* ``dinov3`` -> :class:`DINOv3Backbone`: the DINOv3 ViT loaded from a local Hugging Face folder.

A new backbone (V-JEPA 2, DINO-WM, ...) is a new module with one registration; the world model
builds it by name (``WorldModel(backbone="name", backbone_options={...})``)::

    @BACKBONES.register("my-backbone", description="...")
    class MyBackbone(nn.Module):
        def __init__(self, image_size, pool="cls_mean", freeze=False, width=64): ...

Examples:
    >>> import torch
    >>> enc = ObservationEncoder(SmallViT(image_size=16, patch_size=8, dim=32, depth=1, heads=2),
    ...                          image_size=16, n_dof=7, n_taxels=22)
    >>> z = enc.forward_tensors(torch.zeros(4, 16, 16, 3, dtype=torch.uint8), torch.ones(4, 16, 16),
    ...                         torch.zeros(4, 16, 16), torch.zeros(4, 22), torch.zeros(4, 7),
    ...                         torch.zeros(4, 7))
    >>> z.shape
    torch.Size([4, 384])
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.models.predictor import infer_size
from tactic.registry import Registry

log = logging.getLogger(__name__)

# DINOv3 (LVD-1689M weights) is trained on ImageNet-normalised RGB; depth and mask reuse it.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
POOLS = ("cls", "mean", "cls_mean")

DINOV3_HF_ID = "facebook/dinov3-vits16-pretrain-lvd1689m"
DINOV3_HELP = (
    "Put the DINOv3 weights there in Hugging Face format (a folder with config.json and "
    f"model.safetensors), e.g. `hf download {DINOV3_HF_ID} --local-dir <folder>` on a machine "
    "with network access (the repository is gated: accept the licence on its page first), "
    "then copy the folder here. Loading also needs the optional extra: "
    "`pip install 'tactic[dinov3]'` (transformers>=4.56)."
)


BACKBONES: Registry[nn.Module] = Registry("backbone")
"""Vision backbones of the observation encoder, by name.

A backbone is an ``nn.Module`` class (or builder) called with the keywords ``image_size``
((h, w) px, the size of the images it will see), ``pool`` (a name of :data:`POOLS`) and
``freeze`` (no gradients), plus options of its own (the world model's ``backbone_options``). It
has an ``out_dim`` attribute and maps ImageNet-normalised images (N, 3, h, w) to features
(N, out_dim). It may define ``rebuild_options() -> dict``: keywords that rebuild its
architecture without the files it was loaded from; the world model stores them in its
hyper-parameters, so its checkpoint alone rebuilds the model.

Registration metadata ``world_model_args`` (keyword -> :class:`~tactic.models.WorldModel`
argument) names world-model arguments that feed a keyword; the two built-in backbones use it
for their configuration keys (``vit_*``, ``backbone_path``, ``dinov3_config``), which predate
the registry. A new backbone takes its options from ``backbone_options`` alone.
"""


def pool_tokens(cls: Tensor, patches: Tensor, pool: str) -> Tensor:
    """Pool ViT tokens to one vector: ``cls`` (N, d), ``patches`` (N, P, d) -> (N, d or 2d)."""
    if pool == "cls":
        return cls
    if pool == "mean":
        return patches.mean(1)
    if pool == "cls_mean":
        return torch.cat([cls, patches.mean(1)], dim=-1)
    raise ValueError(f"unknown pool {pool!r}; known: {', '.join(POOLS)}")


def _pool_width(dim: int, pool: str) -> int:
    if pool not in POOLS:
        raise ValueError(f"unknown pool {pool!r}; known: {', '.join(POOLS)}")
    return 2 * dim if pool == "cls_mean" else dim


def _pair(size: int | Sequence[int]) -> tuple[int, int]:
    if isinstance(size, int):
        return size, size
    h, w = size
    return int(h), int(w)


@BACKBONES.register(
    "vit",
    description="small ViT trained from scratch (sized for a CPU)",
    world_model_args={"patch_size": "vit_patch_size", "dim": "vit_dim", "depth": "vit_depth",
                      "heads": "vit_heads"},
)  # fmt: skip
class SmallViT(nn.Module):
    """A ViT trained from scratch: patch embedding, CLS token, pre-norm blocks, pooled output.

    Args:
        image_size: input size, px (H, W or one int for square).
        patch_size: patch side, px.
        dim, depth, heads: token width, blocks, attention heads.
        mlp_ratio: MLP hidden width over ``dim``.
        pool: ``cls`` | ``mean`` (over patches) | ``cls_mean`` (both, concatenated).
        freeze: no gradients into the ViT.
    """

    def __init__(
        self,
        image_size: int | Sequence[int] = 64,
        patch_size: int = 8,
        dim: int = 128,
        depth: int = 4,
        heads: int = 4,
        mlp_ratio: float = 4.0,
        pool: str = "cls_mean",
        freeze: bool = False,
    ) -> None:
        super().__init__()
        h, w = _pair(image_size)
        if h % patch_size or w % patch_size:
            raise ValueError(f"image size {(h, w)} is not a multiple of patch size {patch_size}")
        self.image_size, self.pool = (h, w), pool
        self.out_dim = _pool_width(dim, pool)
        self.patch = nn.Conv2d(3, dim, patch_size, stride=patch_size)
        n = (h // patch_size) * (w // patch_size)
        self.cls = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos = nn.Parameter(torch.randn(1, n + 1, dim) * 0.02)
        layer = nn.TransformerEncoderLayer(
            dim, heads, int(dim * mlp_ratio), dropout=0.0, activation="gelu",
            batch_first=True, norm_first=True,
        )  # fmt: skip
        self.blocks = nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(dim)
        if freeze:
            self.requires_grad_(False)

    def forward(self, x: Tensor) -> Tensor:
        """Normalised images (N, 3, H, W) -> pooled features (N, out_dim)."""
        if tuple(x.shape[-2:]) != self.image_size:
            raise ValueError(
                f"SmallViT was built for {self.image_size} images, got {tuple(x.shape[-2:])}; "
                "set the model's image_size (linked from the DataModule) or image_resize"
            )
        t = self.patch(x).flatten(2).transpose(1, 2)  # (N, P, dim)
        t = torch.cat([self.cls.expand(len(t), -1, -1), t], dim=1) + self.pos
        t = self.norm(self.blocks(t))
        return pool_tokens(t[:, 0], t[:, 1:], self.pool)


def import_transformers():
    """The ``transformers`` module, with a message saying what to install if it is missing."""
    try:
        import transformers
    except ImportError as e:  # a clear message instead of a bare ModuleNotFoundError
        raise ImportError(
            "the DINOv3 backbone needs Hugging Face transformers>=4.56: "
            "`pip install 'tactic[dinov3]'` (or `pip install transformers`)"
        ) from e
    if not hasattr(transformers, "DINOv3ViTModel"):
        raise ImportError(
            f"transformers {transformers.__version__} has no DINOv3ViTModel; "
            "upgrade to transformers>=4.56"
        )
    return transformers


@BACKBONES.register(
    "dinov3",
    description="DINOv3 ViT from a local Hugging Face folder (the paper's backbone)",
    world_model_args={"path": "backbone_path", "config": "dinov3_config"},
)  # fmt: skip
class DINOv3Backbone(nn.Module):
    """DINOv3 ViT loaded from a local folder in Hugging Face ``transformers`` format.

    The folder is what ``save_pretrained`` writes and what the Hub repository
    ``facebook/dinov3-vits16-pretrain-lvd1689m`` holds: ``config.json`` plus
    ``model.safetensors``. Other DINOv3 ViT sizes in the same format load the same way.

    Args:
        path: the weights folder (None: build from ``config``).
        freeze: keep the backbone frozen (no gradients, always in eval mode).
        pool: ``cls`` (DINOv3's pooler output) | ``mean`` (patch tokens) | ``cls_mean``.
        config: a ``DINOv3ViTConfig.to_dict()``; when given and ``path`` does not exist the
            architecture is built from it with random weights, to be filled from a checkpoint's
            state dict (so a world-model checkpoint loads without the original folder).
        image_size: (h, w) px of the images it will see; DINOv3 takes any multiple of its patch
            size, so it is accepted (the registry's common keyword) and not needed.
    """

    def __init__(
        self,
        path: str | Path | None,
        freeze: bool = True,
        pool: str = "cls_mean",
        config: dict | None = None,
        image_size: int | Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        if path is None and config is None:
            raise ValueError("backbone='dinov3' needs backbone_path (a Hugging Face folder)")
        tf = import_transformers()
        p = Path(path or "").expanduser()
        if (p / "config.json").is_file():
            tf.utils.logging.disable_progress_bar()
            self.model = tf.DINOv3ViTModel.from_pretrained(str(p)).float()
        elif config is not None:
            cfg = {k: v for k, v in config.items() if k not in ("transformers_version",)}
            self.model = tf.DINOv3ViTModel(tf.DINOv3ViTConfig(**cfg)).float()
        else:
            raise FileNotFoundError(
                f"no DINOv3 checkpoint at {p} (config.json missing). {DINOV3_HELP}"
            )
        self.pool, self.freeze = pool, freeze
        self.n_registers = int(self.model.config.num_register_tokens)
        self.out_dim = _pool_width(int(self.model.config.hidden_size), pool)
        if freeze:
            self.model.requires_grad_(False)
            self.model.eval()

    def config_dict(self) -> dict:
        """The architecture as plain types (stored in world-model hyper-parameters)."""
        d = self.model.config.to_dict()
        keep = set(type(self.model.config)().to_dict())  # the config's own fields only
        return {k: v for k, v in d.items() if k in keep and k != "transformers_version"}

    def rebuild_options(self) -> dict:
        """Keywords that rebuild this architecture without the weights folder."""
        return {"config": self.config_dict()}

    def train(self, mode: bool = True) -> DINOv3Backbone:
        super().train(mode)
        if self.freeze:
            self.model.eval()  # a frozen backbone never switches to train mode
        return self

    def forward(self, x: Tensor) -> Tensor:
        """Normalised images (N, 3, H, W), H and W multiples of the patch -> (N, out_dim)."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze):
            h = self.model(pixel_values=x).last_hidden_state  # (N, 1 + R + P, d)
        return pool_tokens(h[:, 0], h[:, 1 + self.n_registers :], self.pool)


class CoordConv1d(nn.Module):
    """1D convolution over taxels with the taxel index appended as an input channel.

    The position channel is ``linspace(-1, 1, n)`` over the fixed taxel ordering along the arm
    (CoordConv, Liu et al. 2018), which lets a translation-equivariant convolution learn
    location-dependent features.
    """

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 3, coords: bool = True) -> None:
        super().__init__()
        self.coords = coords
        self.conv = nn.Conv1d(c_in + int(coords), c_out, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor) -> Tensor:
        """(N, C, n) -> (N, c_out, n)."""
        if self.coords:
            pos = torch.linspace(-1.0, 1.0, x.shape[-1], device=x.device, dtype=x.dtype)
            x = torch.cat([x, pos.expand(x.shape[0], 1, -1)], dim=1)
        return self.conv(x)


class TaxelEncoder(nn.Module):
    """Taxel forces (N, n_taxels) in N -> embedding (N, out_dim), ``n_taxels`` of the robot.

    ``log1p(f / force_scale)`` per taxel, CoordConv1d layers with ReLU over the fixed taxel
    ordering, then the feature map (channels x taxels) flattened and projected, so the
    embedding keeps which taxel is pressed (the contact decoder needs it per taxel).
    """

    def __init__(
        self,
        out_dim: int = 48,
        n_taxels: int | None = None,  # N_s, taxels of the robot's skin (required)
        channels: int = 16,
        depth: int = 2,
        kernel_size: int = 3,
        coords: bool = True,
        force_scale: float = 2.0,  # N; f_min, so the contact threshold maps to log(2)
    ) -> None:
        super().__init__()
        if n_taxels is None:
            raise ValueError("TaxelEncoder needs n_taxels (the taxels of the robot's skin)")
        layers: list[nn.Module] = []
        c = 1
        for _ in range(depth):
            layers += [CoordConv1d(c, channels, kernel_size, coords), nn.ReLU()]
            c = channels
        self.net = nn.Sequential(*layers)
        self.out = nn.Linear(channels * n_taxels, out_dim)
        self.n_taxels, self.force_scale = n_taxels, force_scale

    def features(self, forces: Tensor) -> Tensor:
        """The convolutional feature map (N, channels, n_taxels)."""
        return self.net(torch.log1p(forces.clamp_min(0.0) / self.force_scale)[:, None])

    def forward(self, forces: Tensor) -> Tensor:
        if forces.shape[-1] != self.n_taxels:
            raise ValueError(
                f"taxel encoder built for {self.n_taxels} taxels, got {forces.shape[-1]}"
            )
        return self.out(self.features(forces).flatten(1))


class ProprioEncoder(nn.Module):
    """Joint state -> embedding: an MLP on (sin q, cos q, qd / qd_std), (N, 3 n_dof).

    ``n_dof`` is the robot's joint count; None takes it from the length of ``qd_std``.
    With ``raw``, the MLP's input features themselves are appended to its output
    (``out_dim + 3 n_dof`` wide): a lossless, untrainable copy of the joint state. Trained end to
    end with the latent-prediction loss alone, the MLP keeps what is easiest to predict (qd, set
    by the action) and drops q: a fresh decoder recovered q no better than the mean from a
    model trained so (issue 14); the raw features cannot collapse.
    """

    def __init__(
        self,
        out_dim: int = 48,
        hidden: int = 128,
        n_dof: int | None = None,  # n, joints
        qd_std: Sequence[float] | None = None,  # rad/s, per joint; None: unit scale
        raw: bool = False,
    ) -> None:
        super().__init__()
        n_dof = infer_size(n_dof, "n_dof", qd_std)
        self.raw = raw
        self.out_dim = out_dim + (3 * n_dof if raw else 0)
        std = torch.ones(n_dof) if qd_std is None else torch.as_tensor(qd_std, dtype=torch.float32)
        self.register_buffer("qd_std", std.clamp_min(1e-3))
        self.net = nn.Sequential(
            nn.Linear(3 * n_dof, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
            nn.Linear(hidden, out_dim),
        )  # fmt: skip

    def forward(self, q: Tensor, qd: Tensor) -> Tensor:
        """``q`` (N, n) rad, ``qd`` (N, n) rad/s -> (N, out_dim)."""
        x = torch.cat([q.sin(), q.cos(), qd / self.qd_std], dim=-1)
        return torch.cat([self.net(x), x], dim=-1) if self.raw else self.net(x)


def preprocess_images(
    rgb: Tensor, depth: Tensor, mask: Tensor | None, depth_max: float = 2.0
) -> Tensor:
    """Stack the images of N observations for one backbone pass: (M, N, 3, H, W).

    ``rgb`` (N, H, W, 3) uint8, ``depth`` (N, H, W) metres, ``mask`` (N, H, W) in [0, 1] or
    None; M = 3 (rgb, depth, mask) or 2 without the mask. Depth is divided by ``depth_max``
    and clipped to [0, 1]; depth and mask are replicated to three channels; all three are then
    normalised like RGB (ImageNet mean/std).
    """
    x = rgb.permute(0, 3, 1, 2).float() / 255.0  # (N, 3, H, W)
    imgs = [x, (depth / depth_max).clamp(0.0, 1.0)[:, None].expand_as(x)]
    if mask is not None:
        imgs.append(mask.clamp(0.0, 1.0)[:, None].expand_as(x))
    mean = x.new_tensor(IMAGENET_MEAN)[:, None, None]
    std = x.new_tensor(IMAGENET_STD)[:, None, None]
    return (torch.stack(imgs) - mean) / std


class ObservationEncoder(nn.Module):
    """E: contact-centric observation -> z_t (..., d_z), the concatenated modality embeddings.

    Args:
        backbone: the shared vision backbone (``out_dim`` attribute, (N, 3, h, w) -> (N, out)).
        image_size: observation image size, px.
        image_resize: resize images to this square size before the backbone (None: keep).
        depth_max: depth scale, m (depth / depth_max in [0, 1]).
        vision_dim: embedding width per image modality (separate projections, shared backbone).
        tactile_dim, proprio_dim: taxel and proprioceptive embedding widths.
        use_tactile: False drops the taxel encoder (TACTIC-NoTac).
        use_mask: False drops the proximity-mask image (with ``use_tactile=False``:
            TACTIC-NoTacNoMask).
        taxel_channels, taxel_coords: taxel CoordConv width; False removes the position channel.
        n_taxels: taxels of the robot's skin (needed with ``use_tactile``).
        qd_std: per-joint velocity scale for the proprioceptive encoder, rad/s.
        n_dof: joints of the arm; None: the length of ``qd_std``.
        proprio_raw: append the joint-state features to the proprioceptive embedding
            (:class:`ProprioEncoder` ``raw``; ``3 n_dof`` more latent dimensions).
        block_norm: normalise each modality's block of z_t per sample (LayerNorm without
            affine parameters: zero mean, unit variance over the block's dimensions). Bounds
            the latent's scale, which otherwise grew without limit under the multistep loss
            (mean per-dimension variance 0.02 -> 24 in 650 steps), and gives every modality
            the same share of the latent's energy.

    ``d_z = n_images * vision_dim + tactile_dim * use_tactile + proprio_dim``; the paper's
    384 is 3 * 96 + 48 + 48. The ablations drop their embeddings, so their d_z is smaller.
    """

    def __init__(
        self,
        backbone: nn.Module,
        image_size: int | Sequence[int] = 64,
        image_resize: int | None = None,
        depth_max: float = 2.0,
        vision_dim: int = 96,
        tactile_dim: int = 48,
        proprio_dim: int = 48,
        use_tactile: bool = True,
        use_mask: bool = True,
        taxel_channels: int = 16,
        taxel_coords: bool = True,
        n_taxels: int | None = None,  # N_s
        qd_std: Sequence[float] | None = None,  # rad/s
        n_dof: int | None = None,  # n
        proprio_raw: bool = False,
        block_norm: bool = False,
    ) -> None:
        super().__init__()
        self.backbone = backbone
        self.block_norm = block_norm
        self.image_size, self.image_resize, self.depth_max = (
            _pair(image_size),
            image_resize,
            depth_max,
        )
        self.use_tactile, self.use_mask = use_tactile, use_mask
        self.n_images = 3 if use_mask else 2
        self.vision_proj = nn.ModuleList(
            [nn.Linear(backbone.out_dim, vision_dim) for _ in range(self.n_images)]
        )
        self.taxels = (
            TaxelEncoder(tactile_dim, n_taxels, taxel_channels, coords=taxel_coords)
            if use_tactile
            else None
        )
        self.proprio = ProprioEncoder(proprio_dim, n_dof=n_dof, qd_std=qd_std, raw=proprio_raw)
        self.latent_dim = (
            self.n_images * vision_dim + (tactile_dim if use_tactile else 0) + self.proprio.out_dim
        )

    def segments(self) -> dict[str, slice]:
        """Which latent dimensions each modality writes, in the order of the concatenation:
        one projection per image modality (RGB, depth and, with the mask, the proximity
        mask), the taxel embedding (with tactile input), the proprioceptive embedding."""
        names = ["rgb", "depth", "mask"][: self.n_images]
        widths = [proj.out_features for proj in self.vision_proj]
        if self.taxels is not None:
            names.append("tactile")
            widths.append(self.taxels.out.out_features)
        names.append("proprio")
        widths.append(self.latent_dim - sum(widths))
        out, start = {}, 0
        for name, w in zip(names, widths, strict=True):
            out[name] = slice(start, start + w)
            start += w
        return out

    def forward_tensors(
        self, rgb: Tensor, depth: Tensor, mask: Tensor, tactile: Tensor, q: Tensor, qd: Tensor
    ) -> Tensor:
        """Flat batch of N observations (shapes as in :mod:`tactic.keys`) -> z (N, d_z)."""
        n = rgb.shape[0]
        if tuple(rgb.shape[1:3]) != self.image_size:
            raise ValueError(
                f"encoder built for {self.image_size} images, got {tuple(rgb.shape[1:3])}"
            )
        imgs = preprocess_images(rgb, depth, mask if self.use_mask else None, self.depth_max)
        imgs = imgs.flatten(0, 1)  # (M N, 3, H, W): one batched pass for all modalities
        if self.image_resize is not None and tuple(imgs.shape[-2:]) != (self.image_resize,) * 2:
            imgs = F.interpolate(imgs, size=(self.image_resize,) * 2, mode="bilinear",
                                 antialias=True, align_corners=False)  # fmt: skip
        feats = self.backbone(imgs).unflatten(0, (self.n_images, n))  # (M, N, F)
        parts = [proj(f) for proj, f in zip(self.vision_proj, feats, strict=True)]
        if self.taxels is not None:
            parts.append(self.taxels(tactile))
        parts.append(self.proprio(q, qd))
        if self.block_norm:
            parts = [F.layer_norm(x, x.shape[-1:], eps=1e-5) for x in parts]
        return torch.cat(parts, dim=-1)

    def forward(self, obs: TensorDictBase) -> Tensor:
        """``obs`` with batch dims (...) and the observation keys -> z (..., d_z)."""
        bs = obs.batch_size
        flat = obs.reshape(-1) if len(bs) != 1 else obs
        z = self.forward_tensors(
            flat.get(keys.RGB), flat.get(keys.DEPTH),
            flat.get(keys.PROXIMITY) if self.use_mask else None,
            flat.get(keys.TACTILE) if self.use_tactile else None,
            flat.get(keys.Q), flat.get(keys.QD),
        )  # fmt: skip
        return z.reshape(*bs, -1)
