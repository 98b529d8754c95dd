"""The contact-centric world model (C1 encoders + C3 latent dynamics) as a LightningModule.

Train with ``tactic fit --config configs/maze/world_model_cpu.yaml``; the DataModule's action
statistics, velocity scale, image size, taxel count, L and H are linked into ``action_mean``/
``action_std``/``qd_std``/``image_size``/``n_taxels``/``context``/``horizon`` by
:mod:`tactic.cli.fit`; the joint count ``n_dof`` is the length of the action statistics unless
given (sizes come from the robot and the data, never from constants). A batch is a TensorDict
with batch size (B, T), T = L + H, holding the observation keys of :mod:`tactic.keys` and
``keys.ACTION`` (the action at index t is executed after observation t).

Logged metrics (CSV logger by default; ``configs/maze/wandb.yaml`` adds wandb offline):
    ``train/*`` and ``val/*`` loss terms (teacher, multistep, contact_bce, joint_mse, var_hinge)
    and ``latent_var`` (per-batch variance of z, the collapse monitor); per horizon step k of an
    open-loop rollout on held-out windows: ``val/latent_mse_h{k}`` (and the copy-last baseline
    ``val/latent_mse_copy_h{k}``), ``val/latent_rel_mse_h{k}`` (divided by the held-out latent
    variance ``val/latent_var_epoch``), ``val/contact_f1_h{k}`` / ``val/contact_auroc_h{k}``
    (threshold 0.5, contacts = forces above f_min), ``val/joint_err_h{k}`` (rad); ``*_enc``
    variants decode the encoded latents.

Planner-side API (all batched over leading dims):
    ``encode(obs) -> z (..., d_z)``; ``rollout(z_context (N, L, d_z), actions (N, H, n_dof)) ->
    (N, H, d_z)``; ``decode_contacts(z) -> probs (..., n_taxels)``; ``decode_joints(z) -> (...,
    2 n_dof)``.

Examples:
    >>> from tactic import keys
    >>> from tactic.models import WorldModel
    >>> from tactic.testing.models import synthetic_batch
    >>> m = WorldModel(**WorldModel.TINY, image_size=16, n_dof=7, n_taxels=22).eval()
    >>> batch = synthetic_batch(2, 11, image_size=16)
    >>> z = m.encode(batch)                                       # (2, 11, d_z)
    >>> m.rollout(z[:, :3], batch[keys.ACTION][:, 2:10]).shape    # (N, H, d_z)
    torch.Size([2, 8, 96])
"""

from __future__ import annotations

import logging
import pickle
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import Tensor, nn

from tactic import keys
from tactic.checkpoints import check_file
from tactic.models.encoders import BACKBONES, ObservationEncoder
from tactic.models.heads import (
    ContactDecoder,
    JointDecoder,
    joints_to_sincos,
    sincos_to_joints,
    wrap_angle,
)
from tactic.models.losses import (
    auroc_from_histogram,
    contact_histogram,
    f1_from_histogram,
    latent_losses,
    latent_sq_error,
    modality_weights,
    variance_hinge,
)
from tactic.models.predictor import ActionEncoder, LatentPredictor, infer_size
from tactic.pretrained import PretrainedMixin

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1  # bump when a change makes old checkpoints unloadable
# hyper-parameters that do not change the module structure; the rest must match on load
_NON_ARCH = {
    "action_mean", "action_std", "qd_std", "lr", "backbone_lr", "weight_decay", "cosine",
    "k_roll", "rollout_weight", "contact_weight", "joint_weight", "var_weight", "var_target",
    "contact_threshold", "contact_pos_weight", "backbone_path", "freeze_backbone",
    "modality_balance", "goal_scale",
}  # fmt: skip


def _floats(x: Any) -> list[float] | None:
    """Statistics as plain floats (safe to store in hyper-parameters and YAML)."""
    if x is None:
        return None
    return [float(v) for v in torch.as_tensor(x, dtype=torch.float64).flatten()]


def _size(x: int | Sequence[int]) -> tuple[int, int]:
    if isinstance(x, int):
        return (x, x)
    h, w = (int(v) for v in x)
    return (h, w)


@contextmanager
def own_hyperparameters() -> Iterator[None]:
    """Let a LightningModule built inside another record its own hyper-parameters.

    LightningCLI instantiates the top-level model inside a context that makes every
    ``save_hyperparameters()`` record the CLI's config; a module built within (the draft's full
    model) would otherwise store its parent's arguments.
    """
    from lightning.pytorch.core.mixins import hparams_mixin

    var = getattr(hparams_mixin, "_given_hyperparameters", None)  # Lightning >= 2.3
    token = var.set(None) if var is not None else None
    try:
        yield
    finally:
        if token is not None:
            var.reset(token)


def check_checkpoint(
    checkpoint: dict, name: str, hparams: Mapping[str, Any], non_arch: set[str]
) -> None:
    """Raise a clear error when ``checkpoint`` was written by another class or configuration.

    Args:
        checkpoint: the loaded checkpoint dict.
        name: the class expected to have written it.
        hparams: the hyper-parameters of the model it is loaded into.
        non_arch: hyper-parameters that may differ (training settings, statistics).
    """
    meta = checkpoint.get("tactic")
    if meta is None:
        raise ValueError(f"not a tactic {name} checkpoint (no 'tactic' entry)")
    if meta.get("model") != name:
        raise ValueError(f"checkpoint holds a {meta.get('model')}, not a {name}")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"checkpoint format {meta.get('format')} but this code reads format "
            f"{CHECKPOINT_FORMAT}; retrain or use the matching tactic version"
        )
    saved = checkpoint.get("hyper_parameters", {})
    diff = {
        k: (saved[k], v)
        for k, v in hparams.items()
        if k in saved and k not in non_arch and not k.startswith("_") and saved[k] != v
    }
    if diff:
        lines = ", ".join(f"{k}: checkpoint {a!r} vs model {b!r}" for k, (a, b) in diff.items())
        raise ValueError(f"checkpoint was trained with a different {name} configuration: {lines}")


def load_checked(
    cls: type[pl.LightningModule],
    path: str | Path,
    map_location: Any,
    non_arch: set[str],
    defaults: Callable[[dict], dict] | None = None,
    **overrides: Any,
) -> pl.LightningModule:
    """``cls.load_from_checkpoint`` with weights-only deserialisation and a configuration check.

    ``overrides`` of structural hyper-parameters that differ from the checkpoint's are refused
    with a clear message (Lightning would fail later with state-dict size mismatches).
    ``defaults(checkpoint) -> dict`` gives hyper-parameters that older checkpoints lack
    (``overrides`` take precedence).

    Raises:
        FileNotFoundError, IsADirectoryError, ValueError: ``path`` is missing, a directory,
            empty or not a readable checkpoint (the message names the file).
        pickle.UnpicklingError: the file would run code when unpickled (refused).
    """
    ckpt = read_checkpoint(path, f"{cls.__name__} checkpoint")
    overrides = {**(defaults(ckpt) if defaults is not None else {}), **overrides}
    path = str(path)
    check_checkpoint(ckpt, cls.__name__, {**ckpt.get("hyper_parameters", {}), **overrides},
                     non_arch)  # fmt: skip
    model = cls.load_from_checkpoint(
        path, map_location=map_location, weights_only=True, **overrides
    )
    return model.eval()


def read_checkpoint(path: str | Path, what: str = "checkpoint", map_location: Any = "cpu") -> dict:
    """``torch.load`` of a checkpoint file, weights only (no code runs), with errors naming it.

    Raises:
        FileNotFoundError, IsADirectoryError: ``path`` is missing or a directory.
        ValueError: the file is empty, truncated or not a checkpoint.
        pickle.UnpicklingError: the file would run code when unpickled (refused by the
            weights-only unpickler; the message names the file).
    """
    p = check_file(path, what)
    try:
        ckpt = torch.load(str(p), map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:  # also the weights-only refusal of code-running pickles
        raise pickle.UnpicklingError(f"{what} {p} cannot be loaded safely: {e}") from e
    except (EOFError, RuntimeError, OSError) as e:  # truncated file, not a torch archive
        raise ValueError(
            f"{what} {p} is not a readable checkpoint ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(ckpt, dict):
        raise ValueError(f"{what} {p} holds a {type(ckpt).__name__}, not a checkpoint dict")
    return ckpt


def infer_sizes(
    hparams: Mapping[str, Any], state_dict: Mapping[str, Tensor], prefix: str = ""
) -> dict[str, int]:
    """World-model sizes missing from the hyper-parameters of an older checkpoint.

    ``n_dof`` was not a hyper-parameter before sizes came from the robot; without action
    statistics (whose length gives it) it is read from the action encoder's buffer, and a
    missing ``n_taxels`` from the contact decoder's output layer.

    Args:
        hparams: the world model's saved hyper-parameters.
        state_dict: the checkpoint's state dict; ``prefix`` is the world model's key prefix
            (``"full."`` inside a draft checkpoint).

    Returns:
        the sizes to add (empty when the hyper-parameters determine them).
    """
    out: dict[str, int] = {}
    stats = [hparams.get(k) for k in ("action_mean", "action_std", "qd_std")]
    mean = state_dict.get(f"{prefix}action_encoder.mean")
    if hparams.get("n_dof") is None and all(s is None for s in stats) and mean is not None:
        out["n_dof"] = int(mean.shape[0])
    bias = [k for k in state_dict if k.startswith(f"{prefix}contact_decoder.net.")
            and k.endswith(".bias")]  # fmt: skip
    if hparams.get("n_taxels") is None and bias:
        last = max(bias, key=lambda k: int(k.split(".")[-2]))
        out["n_taxels"] = int(state_dict[last].shape[0])
    return out


def _saved_sizes(ckpt: dict) -> dict[str, int]:
    return infer_sizes(ckpt.get("hyper_parameters", {}), ckpt.get("state_dict", {}))


_SLIM_KEYS = ("state_dict", "hyper_parameters", "hparams_name", "tactic", "epoch", "global_step",
              "pytorch-lightning_version")  # fmt: skip


def slim_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Copy a training checkpoint without optimizer and loop state (for shipping).

    The result still loads with ``WorldModel.load`` / ``DraftWorldModel.load`` and reproduces
    the same predictions; it cannot resume training.
    """
    ckpt = read_checkpoint(src)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: ckpt[k] for k in _SLIM_KEYS if k in ckpt}, dst)
    return dst


def build_backbone(
    name: str,
    image_size: tuple[int, int] | int,
    pool: str,
    freeze: bool,
    legacy: Mapping[str, Any],
    options: Mapping[str, Any] | None = None,
) -> tuple[nn.Module, dict[str, Any], dict[str, Any] | None]:
    """Build the registered backbone ``name`` for a world model.

    Args:
        name: a name in :data:`~tactic.models.encoders.BACKBONES`.
        image_size: (h, w) px (or one int) of the images the backbone sees.
        pool, freeze: the common keywords of every backbone.
        legacy: the world model's configuration keys that predate the registry (``vit_*``,
            ``backbone_path``, ``dinov3_config``); those the entry's ``world_model_args`` names
            feed its keywords.
        options: more keywords of the backbone (``backbone_options``), taking precedence.

    Returns:
        ``(backbone, legacy, options)``: the module, and the configuration updated with the
        backbone's ``rebuild_options()`` (what rebuilds it without its weight files).

    Raises:
        KeyError: for an unknown name (listing the known ones); TypeError: for an option the
        backbone does not take.
    """
    entry = BACKBONES.entry(name)
    fed = dict(entry.meta.get("world_model_args", {}))  # keyword -> world-model argument
    kw = {k: legacy[arg] for k, arg in fed.items()}
    kw.update(options or {})
    net = BACKBONES.make(name, image_size=_size(image_size), pool=pool, freeze=freeze, **kw)
    legacy, options = dict(legacy), (dict(options) if options is not None else None)
    rebuild = getattr(net, "rebuild_options", None)
    for k, v in (rebuild() if callable(rebuild) else {}).items():
        if k in fed:
            legacy[fed[k]] = v
        else:
            options = {**(options or {}), k: v}
    return net, legacy, options


class WorldModel(PretrainedMixin, pl.LightningModule):
    """Encoders E, action encoder phi_act, predictor F_l and decoders psi, trained end to end.

    Args (data, linked from the DataModule by ``tactic fit``):
        action_mean, action_std: per-dimension action statistics (rad/s), stored in the
            checkpoint (hyper-parameters and buffers).
        qd_std: per-joint velocity scale for the proprioceptive encoder (rad/s).
        image_size: observation images, px; n_taxels: taxels of the robot's skin (required).
        n_dof: joints of the arm (the action size); None: the length of the action statistics.

    Args (encoders, C1):
        backbone: a name registered in :data:`tactic.models.encoders.BACKBONES`: ``vit`` (small,
            from scratch) or ``dinov3`` (local Hugging Face folder ``backbone_path``, the format
            of ``facebook/dinov3-vits16-pretrain-lvd1689m``).
        backbone_options: keywords of the registered backbone beyond those the keys below give
            (a new backbone takes all of its options from here).
        freeze_backbone: no gradients into the backbone (the projections still train).
        vit_*: size of the small ViT; pool: ``cls`` | ``mean`` | ``cls_mean``.
        image_resize: resize images to this square size before the backbone (None: keep).
        depth_max: depth scale, m. vision_dim/tactile_dim/proprio_dim: embedding widths; their
            concatenation is z_t. proprio_raw: the joint-state features themselves also enter z_t
            (``3 n_dof`` more dimensions; see :class:`~tactic.models.encoders.ProprioEncoder`).
            block_norm: LayerNorm (no affine) on each modality's block of z_t.
            use_tactile/use_mask: False for the ablations.

    Args (dynamics, C3): context (L), horizon (H, for validation rollouts), action_dim (d_a),
        pred_dim/pred_depth/pred_heads (predictor size), action_input (the action embedding is
        also added to each token, see :class:`~tactic.models.predictor.LatentPredictor`).

    Args (loss): k_roll, rollout_weight (K_roll, lambda_k); contact_weight, joint_weight
        (decoder terms on encoded and predicted latents); var_weight, var_target (collapse guard:
        hinge on the per-dimension std of z, VICReg-style); modality_balance (weigh each
        modality's latent block equally in the latent losses instead of by its width);
        contact_threshold (f_min, N);
        contact_pos_weight (weight of the rare positive class in the contact BCE).

    Args (optimisation): lr, weight_decay (AdamW), backbone_lr (None: lr), cosine (cosine decay
        over the run).

    Args (calibration): goal_scale, latent units of ``mean_d (z - z_g)^2`` per m^2 of
        end-effector distance, fitted after training by ``tactic bench goal-scale --write``
        (:mod:`tactic.models.goal_scale`); the hybrid planner then weighs c_goal in the units of
        the kinematic position term.
    """

    # a tiny configuration for tests and docs (d_z = 3 * 16 + 24 + 24 = 96)
    TINY: dict = dict(
        vit_patch_size=8, vit_dim=32, vit_depth=1, vit_heads=2, vision_dim=16,
        tactile_dim=24, proprio_dim=24, pred_dim=32, pred_depth=2, pred_heads=4,
    )  # fmt: skip

    def __init__(
        self,
        # data (linked from the DataModule)
        action_mean: list[float] | None = None,  # per-dim action mean, rad/s
        action_std: list[float] | None = None,  # per-dim action std, rad/s
        qd_std: list[float] | None = None,  # per-joint velocity std, rad/s
        image_size: int | tuple[int, int] = 64,  # px
        n_taxels: int | None = None,  # N_s, taxels of the robot's skin (required)
        n_dof: int | None = None,  # n, joints; None: the length of the action statistics
        # encoders (C1)
        backbone: str = "vit",  # DINOv3 in the paper; the small ViT trains on a CPU
        backbone_options: dict | None = None,  # more keywords of the registered backbone
        backbone_path: str | None = None,  # HF folder of the DINOv3 weights
        freeze_backbone: bool = False,
        vit_patch_size: int = 8,
        vit_dim: int = 128,
        vit_depth: int = 4,
        vit_heads: int = 4,
        pool: str = "cls_mean",
        image_resize: int | None = None,
        depth_max: float = 2.0,  # m, depth / depth_max in [0, 1]
        vision_dim: int = 96,  # per image modality; 3 * 96 + 48 + 48 = d_z = 384
        tactile_dim: int = 48,
        proprio_dim: int = 48,
        proprio_raw: bool = False,  # also (sin q, cos q, qd / qd_std) themselves in z_t
        block_norm: bool = False,  # each modality's block of z_t normalised per sample
        use_tactile: bool = True,  # False: TACTIC-NoTac
        use_mask: bool = True,  # False (and no tactile): TACTIC-NoTacNoMask
        # latent dynamics F_l (C3)
        context: int = 3,  # L, latent history length
        horizon: int = 8,  # H, prediction horizon
        action_dim: int = 10,  # d_a, action embedding
        pred_dim: int = 384,  # predictor hidden size
        pred_depth: int = 6,  # predictor blocks
        pred_heads: int = 8,  # predictor attention heads
        action_input: bool = False,  # also add phi_act(a_j) to token j (not only AdaLN)
        # decoders psi
        contact_hidden: tuple[int, ...] = (64, 32),  # psi_force hidden dims
        joint_hidden: tuple[int, ...] = (128, 128),
        contact_threshold: float = 2.0,  # N, f_min: contact labels are forces above it
        contact_pos_weight: float = 1.0,  # BCE weight of contacts (1: the paper's plain BCE)
        # loss
        k_roll: int = 2,  # K_roll
        rollout_weight: float = 0.25,  # lambda_k
        contact_weight: float = 1.0,
        joint_weight: float = 1.0,
        var_weight: float = 1.0,
        var_target: float = 1.0,
        modality_balance: bool = False,  # each modality's block weighs 1/M in the latent loss
        # optimisation
        lr: float = 5e-4,  # AdamW learning rate (predictor)
        backbone_lr: float | None = None,
        weight_decay: float = 0.01,
        cosine: bool = False,
        dinov3_config: dict | None = None,  # filled in automatically; rebuilds DINOv3 on load
        # latent units per m^2 of end-effector distance (tactic.models.goal_scale; None: not
        # calibrated, c_goal stays in latent units)
        goal_scale: float | None = None,
    ) -> None:
        super().__init__()
        action_mean, action_std, qd_std = _floats(action_mean), _floats(action_std), _floats(qd_std)
        n_dof = infer_size(n_dof, "n_dof", action_mean, action_std, qd_std)
        if n_taxels is None:
            raise ValueError(
                "WorldModel needs n_taxels (the taxels of the robot's skin; `tactic fit` links "
                "it from the DataModule)"
            )
        image_size = _size(image_size)
        contact_hidden, joint_hidden = tuple(contact_hidden), tuple(joint_hidden)
        if action_mean is None or action_std is None:
            log.warning("WorldModel built without action statistics: actions are not normalised")
        # the configuration keys that predate the backbone registry, by name; a registered
        # backbone says which of them feed its keywords (meta "world_model_args")
        legacy = {"vit_patch_size": vit_patch_size, "vit_dim": vit_dim, "vit_depth": vit_depth,
                  "vit_heads": vit_heads, "backbone_path": backbone_path,
                  "dinov3_config": dinov3_config}  # fmt: skip
        net, legacy, backbone_options = build_backbone(
            backbone, image_resize or image_size, pool, freeze_backbone, legacy, backbone_options
        )
        if freeze_backbone:
            net.requires_grad_(False)
        self.save_hyperparameters()
        # under LightningCLI the recorded values are the CLI's; store the normalised ones
        # (plain floats, tuples, sizes, the DINOv3 architecture) so a checkpoint rebuilds the
        # model
        self.hparams.update(
            action_mean=action_mean, action_std=action_std, qd_std=qd_std, image_size=image_size,
            contact_hidden=contact_hidden, joint_hidden=joint_hidden, n_dof=n_dof,
            n_taxels=int(n_taxels), dinov3_config=legacy["dinov3_config"],
            backbone_options=backbone_options,
        )  # fmt: skip
        self.encoder = ObservationEncoder(
            net, image_size, image_resize, depth_max, vision_dim, tactile_dim, proprio_dim,
            use_tactile, use_mask, n_taxels=n_taxels, qd_std=qd_std, n_dof=n_dof,
            proprio_raw=proprio_raw, block_norm=block_norm,
        )  # fmt: skip
        d_z = self.encoder.latent_dim
        self.latent_dim = d_z
        self.action_encoder = ActionEncoder(action_dim, n_dof, action_mean, action_std)
        self.predictor = LatentPredictor(d_z, action_dim, context, pred_dim, pred_depth, pred_heads,
                                         action_input=action_input)  # fmt: skip
        w = modality_weights(self.encoder.segments(), d_z) if modality_balance else None
        self.register_buffer("latent_weight", w, persistent=False)
        self.contact_decoder = ContactDecoder(d_z, n_taxels, contact_hidden)
        self.joint_decoder = JointDecoder(d_z, n_dof, joint_hidden)
        self._val: dict[str, Tensor] = {}

    # ------------------------------------------------------------------ planner-side API
    @classmethod
    def load(cls, path: str | Path, map_location: Any = "cpu", **overrides: Any) -> WorldModel:
        """Load a checkpoint with weights-only (safe) deserialisation, in eval mode.

        Checkpoints written before ``n_dof`` was a hyper-parameter get it from their action
        statistics (or, without them, from the action encoder's buffer; see
        :func:`infer_sizes`).

        Raises:
            FileNotFoundError, IsADirectoryError, ValueError: the file is missing, a
                directory, empty or unreadable, or holds another model or configuration.
        """
        return load_checked(cls, path, map_location, _NON_ARCH, _saved_sizes, **overrides)

    @property
    def context(self) -> int:
        return self.hparams.context

    def encode(self, obs: TensorDictBase) -> Tensor:
        """Observations with batch dims (...) -> latents z (..., d_z)."""
        return self.encoder(obs)

    def embed_actions(self, actions: Tensor) -> Tensor:
        """phi_act: actions (..., T, n_dof) rad/s -> (..., T, d_a)."""
        return self.action_encoder(actions)

    def rollout(
        self, z_context: Tensor, actions: Tensor, context_actions: Tensor | None = None
    ) -> Tensor:
        """F_l rollout with a sliding window, batched over particles.

        Args:
            z_context: (N, L, d_z) latents z_{t-L+1..t} (N = 1 broadcasts over the actions).
            actions: (N, H, n_dof) candidate actions a_t..a_{t+H-1}, rad/s.
            context_actions: (N or 1, L-1, n_dof) actions executed after the first L-1 context
                frames (a_{t-L+1}..a_{t-1}); None assumes the dataset-mean action (less
                accurate: the model was trained with the true ones).

        Returns:
            (N, H, d_z) predicted latents z_hat_{t+1..t+H}.
        """
        return self.rollout_with(self.predictor.rollout, z_context, actions, context_actions)

    def rollout_with(
        self, roll, z_context: Tensor, actions: Tensor, context_actions: Tensor | None = None
    ) -> Tensor:
        """:meth:`rollout` through another predictor's ``roll(z (N, L, d_z), c (N, L-1+H, d_a))``.

        The action embedding and the context-action default are this model's (the draft
        predictor shares them).
        """
        N, L = actions.shape[0], z_context.shape[1]
        if context_actions is None:
            context_actions = self.action_encoder.mean.expand(1, L - 1, -1)
        u = torch.cat([context_actions.expand(N, L - 1, -1), actions], dim=1)
        return roll(z_context.expand(N, -1, -1), self.embed_actions(u))

    def decode_contacts(self, z: Tensor) -> Tensor:
        """Per-taxel contact probabilities (..., n_taxels) from latents (..., d_z)."""
        return torch.sigmoid(self.contact_decoder(z))

    def decode_joints(self, z: Tensor) -> Tensor:
        """(sin q, cos q) (..., 2 n_dof) from latents (..., d_z); ``sincos_to_joints`` gives q."""
        return self.joint_decoder(z)

    def decode_q(self, z: Tensor) -> Tensor:
        """Joint positions (..., n_dof) rad from latents (..., d_z)."""
        return sincos_to_joints(self.decode_joints(z))

    # ------------------------------------------------------------------ training
    def losses(self, batch: TensorDictBase) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
        """All loss terms on a (B, T) batch; returns ``(losses, tensors for metrics)``."""
        hp = self.hparams
        L = hp.context
        if batch.batch_size[1] <= L:
            raise ValueError(f"segments of T={batch.batch_size[1]} steps, need more than L={L}")
        z = self.encode(batch)  # (B, T, d_z)
        c = self.embed_actions(batch.get(keys.ACTION))  # (B, T, d_a)
        teacher, multistep, z_hat = latent_losses(
            self.predictor.step, z, c, L, hp.k_roll, hp.rollout_weight, self.latent_weight
        )
        labels = (batch.get(keys.TACTILE) > hp.contact_threshold).float()  # (B, T, n_taxels)
        sincos = joints_to_sincos(batch.get(keys.Q))  # (B, T, 2 n_dof)
        both = torch.cat([z, z_hat], dim=1)  # decoders see encoded and predicted latents
        contact = F.binary_cross_entropy_with_logits(
            self.contact_decoder(both), torch.cat([labels, labels[:, L:]], dim=1),
            pos_weight=both.new_tensor(hp.contact_pos_weight),
        )  # fmt: skip
        joint = F.mse_loss(self.joint_decoder(both), torch.cat([sincos, sincos[:, L:]], dim=1))
        var_loss, var = variance_hinge(z, hp.var_target)
        total = (
            teacher + multistep + hp.contact_weight * contact + hp.joint_weight * joint
            + hp.var_weight * var_loss
        )  # fmt: skip
        out = {
            "loss": total, "teacher": teacher, "multistep": multistep, "contact_bce": contact,
            "joint_mse": joint, "var_hinge": var_loss, "latent_var": var.mean(),
            "latent_std_min": var.min().sqrt(),
        }  # fmt: skip
        return out, {"z": z, "c": c, "labels": labels}

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        terms, _ = self.losses(batch)
        self.log_dict({f"train/{k}": v for k, v in terms.items()}, prog_bar=False,
                      batch_size=batch.batch_size[0])  # fmt: skip
        self.log("train_loss", terms["loss"], prog_bar=True, batch_size=batch.batch_size[0],
                 logger=False)  # fmt: skip
        return terms["loss"]

    # ------------------------------------------------------------------ validation
    def on_validation_epoch_start(self) -> None:
        self._val = {}

    def _acc(self, name: str, value: Tensor) -> None:
        self._val[name] = self._val[name] + value if name in self._val else value

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        terms, t = self.losses(batch)
        B = batch.batch_size[0]
        self.log_dict({f"val/{k}": v for k, v in terms.items()}, batch_size=B)
        z, c, labels = t["z"], t["c"], t["labels"]
        L = self.hparams.context
        # open-loop rollout from the first L latents, as the planner uses the model
        z_hat = self.predictor.rollout(z[:, :L], c[:, :-1])  # (B, H, d)
        self._horizon_metrics("val", batch, z, z_hat, labels)
        flat = z.detach().flatten(0, 1).double()  # variance over the whole validation set
        self._acc("val/z_sum", flat.sum(0))
        self._acc("val/z_sq", flat.pow(2).sum(0))
        self._acc("val/z_n", flat.new_tensor(len(flat)))

    def _horizon_metrics(
        self, prefix: str, batch: TensorDictBase, z: Tensor, z_hat: Tensor, labels: Tensor
    ) -> None:
        """Per-horizon-step latent error, joint error and contact histograms of a rollout."""
        L, B, H = self.hparams.context, z.shape[0], z_hat.shape[1]
        err = latent_sq_error(z_hat, z[:, L:]).mean(0)  # (H,)
        copy = latent_sq_error(z[:, L - 1 : L], z[:, L:]).mean(0)  # baseline: z_t persists
        q_err = wrap_angle(self.decode_q(z_hat) - batch.get(keys.Q)[:, L:]).abs().mean((0, 2))
        log = {}
        for k in range(H):
            log[f"{prefix}/latent_mse_h{k + 1}"] = err[k]
            log[f"{prefix}/latent_mse_copy_h{k + 1}"] = copy[k]
            log[f"{prefix}/joint_err_h{k + 1}"] = q_err[k]
        log[f"{prefix}/latent_mse"] = err.mean()
        log[f"{prefix}/latent_mse_copy"] = copy.mean()
        log[f"{prefix}/joint_err"] = q_err.mean()
        log[f"{prefix}/joint_err_enc"] = (
            wrap_angle(self.decode_q(z) - batch.get(keys.Q)).abs().mean()
        )
        self.log_dict(log, batch_size=B)
        self._acc(f"{prefix}/err_sum", err.detach().double() * B)  # for the relative error
        self._acc(f"{prefix}/err_n", err.new_tensor(B, dtype=torch.float64))
        probs = self.decode_contacts(torch.cat([z[:, L - 1 : L], z_hat], dim=1))  # (B, 1+H, n)
        hist = torch.stack(
            [contact_histogram(probs[:, k], labels[:, L - 1 + k]) for k in range(H + 1)]
        )  # (1 + H, 2, bins); step 0 is the decoder on the encoded z_t
        self._acc(f"{prefix}/contact_hist", hist)
        self._acc(f"{prefix}/contact_hist_enc", contact_histogram(self.decode_contacts(z), labels))

    def on_validation_epoch_end(self) -> None:
        self._log_contact_metrics("val")

    def _log_contact_metrics(self, prefix: str) -> None:
        hist = self._val.get(f"{prefix}/contact_hist")
        if hist is None:
            return
        out = {}
        for k in range(1, hist.shape[0]):
            out[f"{prefix}/contact_f1_h{k}"] = f1_from_histogram(hist[k])
            out[f"{prefix}/contact_auroc_h{k}"] = auroc_from_histogram(hist[k])
        pooled = hist[1:].sum(0)
        out[f"{prefix}/contact_f1"] = f1_from_histogram(pooled)
        out[f"{prefix}/contact_auroc"] = auroc_from_histogram(pooled)
        enc = self._val[f"{prefix}/contact_hist_enc"]
        out[f"{prefix}/contact_f1_enc"] = f1_from_histogram(enc)
        out[f"{prefix}/contact_auroc_enc"] = auroc_from_histogram(enc)
        out[f"{prefix}/contact_rate"] = float(enc[1].sum() / enc.sum().clamp_min(1))
        # F1 at the best threshold on this set (optimistic; the 0.5 figure is the honest one)
        out[f"{prefix}/contact_f1_best"] = max(
            f1_from_histogram(pooled, t / pooled.shape[1]) for t in range(1, pooled.shape[1])
        )
        if f"{prefix}/z_n" in self._val:
            n = self._val[f"{prefix}/z_n"]
            mean = self._val[f"{prefix}/z_sum"] / n
            var = (self._val[f"{prefix}/z_sq"] / n - mean**2) * n / (n - 1).clamp_min(1)
            out[f"{prefix}/latent_var_epoch"] = float(var.mean())
            out[f"{prefix}/latent_std_min_epoch"] = float(var.clamp_min(0).min().sqrt())
            # rollout error relative to the latent variance: scale-free, so comparable across
            # epochs and models (the latent scale is learned)
            rel = self._val[f"{prefix}/err_sum"] / self._val[f"{prefix}/err_n"] / var.mean()
            for k in range(len(rel)):
                out[f"{prefix}/latent_rel_mse_h{k + 1}"] = float(rel[k])
            out[f"{prefix}/latent_rel_mse"] = float(rel.mean())
        self.log_dict({k: torch.tensor(v, dtype=torch.float32) for k, v in out.items()})

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self):
        hp = self.hparams
        bb = [p for p in self.encoder.backbone.parameters() if p.requires_grad]
        bb_ids = {id(p) for p in bb}
        rest = [p for p in self.parameters() if p.requires_grad and id(p) not in bb_ids]
        groups = [{"params": rest, "lr": hp.lr}]
        if bb:
            groups.append({"params": bb, "lr": hp.backbone_lr or hp.lr})
        opt = torch.optim.AdamW(groups, lr=hp.lr, weight_decay=hp.weight_decay)
        if not hp.cosine:
            return opt
        steps = max(1, int(self.trainer.estimated_stepping_batches))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["tactic"] = {"model": type(self).__name__, "format": CHECKPOINT_FORMAT}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        check_checkpoint(checkpoint, type(self).__name__, self.hparams, _NON_ARCH)
