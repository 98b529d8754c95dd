"""F_l^draft: the two-fidelity draft predictor, distilled from a trained :class:`WorldModel`.

The draft shares the world model's encoders and action embedding phi_act (frozen) and learns a
two-layer MLP predictor by teacher forcing: on ground-truth windows it imitates the full
predictor's one-step output (paper, Appendix D2). Its checkpoint embeds the full model (weights
and hyper-parameters), so one draft checkpoint gives both fidelities:

    draft = DraftWorldModel.load("checkpoints/draft.ckpt")
    z = draft.encode(obs)                                   # shared encoders
    z_draft = draft.rollout(z_ctx, actions)                 # (N, H, d_z), all particles
    z_full = draft.full.rollout(z_ctx, actions[top_m])      # re-score the top-M

Train with ``tactic fit --config configs/maze/draft_cpu.yaml --model.init_args.teacher
runs/world_model_cpu/.../last.ckpt``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from tensordict import TensorDictBase
from torch import Tensor

from tactic import keys
from tactic.models.losses import (
    contact_histogram,
    context_windows,
    f1_from_histogram,
    latent_sq_error,
)
from tactic.models.predictor import DraftPredictor
from tactic.models.world_model import (
    CHECKPOINT_FORMAT,
    WorldModel,
    check_checkpoint,
    infer_sizes,
    load_checked,
    own_hyperparameters,
)
from tactic.pretrained import PretrainedMixin

_NON_ARCH = {"teacher", "lr", "weight_decay", "gt_weight", "teacher_hparams"}


def _teacher_sizes(ckpt: dict) -> dict:
    """The embedded world model's sizes that an older draft checkpoint lacks (see
    :func:`~tactic.models.world_model.infer_sizes`), as a ``teacher_hparams`` override."""
    hp = ckpt.get("hyper_parameters", {}).get("teacher_hparams")
    if hp is None:
        return {}
    sizes = infer_sizes(hp, ckpt.get("state_dict", {}), prefix="full.")
    return {"teacher_hparams": {**hp, **sizes}} if sizes else {}


class DraftWorldModel(PretrainedMixin, pl.LightningModule):
    """Draft latent predictor trained to imitate a frozen full world model.

    Args:
        teacher: path of the trained :class:`WorldModel` checkpoint (read once, at training
            start; afterwards its weights and hyper-parameters live in this checkpoint).
        hidden: width of the draft MLP (the paper gives two layers, not the width).
        gt_weight: weight of an extra loss against the true next latent (0: pure imitation,
            as in the paper).
        lr, weight_decay: AdamW.
        teacher_hparams: filled in automatically from ``teacher``.
    """

    def __init__(
        self,
        teacher: str | None = None,
        hidden: int = 256,
        gt_weight: float = 0.0,
        lr: float = 5e-4,
        weight_decay: float = 0.01,
        teacher_hparams: dict | None = None,
    ) -> None:
        super().__init__()
        if teacher_hparams is None and teacher is None:
            raise ValueError("DraftWorldModel needs a teacher checkpoint path")
        if teacher_hparams is None and not Path(teacher).expanduser().exists():
            raise FileNotFoundError(
                f"teacher checkpoint {teacher} not found: train the world model first "
                "(tactic fit --config configs/maze/world_model_cpu.yaml) and pass its "
                "checkpoint as --model.init_args.teacher"
            )
        with own_hyperparameters():
            if teacher_hparams is not None:  # loading a draft checkpoint: weights come with it
                full = WorldModel(**teacher_hparams)
            else:
                full = WorldModel.load(teacher)
        teacher_hparams = {k: v for k, v in full.hparams.items() if not k.startswith("_")}
        self.save_hyperparameters()
        self.hparams["teacher_hparams"] = teacher_hparams  # also under LightningCLI
        self.full = full.requires_grad_(False).eval()
        hp = full.hparams
        self.draft = DraftPredictor(full.latent_dim, hp.action_dim, hp.context, hidden)
        self._val: dict[str, Tensor] = {}

    def pretrained_config(self) -> dict:
        """The draft's keywords, with the embedded teacher's configuration as its own
        (:meth:`WorldModel.pretrained_config`, so only WorldModel's keywords)."""
        return {**super().pretrained_config(), "teacher_hparams": self.full.pretrained_config()}

    @classmethod
    def load(cls, path: str | Path, map_location: Any = "cpu") -> DraftWorldModel:
        """Load a draft checkpoint (weights-only, safe), in eval mode.

        Raises:
            FileNotFoundError, IsADirectoryError, ValueError: the file is missing, a
                directory, empty or unreadable, or holds another model (messages name it).
        """
        return load_checked(cls, path, map_location, _NON_ARCH, _teacher_sizes)

    def train(self, mode: bool = True) -> DraftWorldModel:
        super().train(mode)
        self.full.eval()  # the teacher never trains
        return self

    # ------------------------------------------------------------------ planner-side API
    @property
    def context(self) -> int:
        return self.full.context

    @property
    def latent_dim(self) -> int:
        return self.full.latent_dim

    def encode(self, obs: TensorDictBase) -> Tensor:
        return self.full.encode(obs)

    def decode_contacts(self, z: Tensor) -> Tensor:
        return self.full.decode_contacts(z)

    def decode_joints(self, z: Tensor) -> Tensor:
        return self.full.decode_joints(z)

    def rollout(
        self, z_context: Tensor, actions: Tensor, context_actions: Tensor | None = None
    ) -> Tensor:
        """Draft rollout, same contract as :meth:`WorldModel.rollout`: (N, H, d_z)."""
        return self.full.rollout_with(self.draft.rollout, z_context, actions, context_actions)

    # ------------------------------------------------------------------ training
    def losses(self, batch: TensorDictBase) -> dict[str, Tensor]:
        L = self.full.context
        with torch.no_grad():
            z = self.full.encode(batch)  # (B, T, d)
            c = self.full.embed_actions(batch.get(keys.ACTION))
            B, T, d = z.shape
            H = T - L
            zw = context_windows(z, L)[:, :H].flatten(0, 1)  # (B H, L, d)
            cw = context_windows(c, L)[:, :H].flatten(0, 1)
            target = self.full.predictor.step(zw, cw).view(B, H, d)  # the full model's output
        pred = self.draft.step(zw, cw).view(B, H, d)
        imitation = latent_sq_error(pred, target).sum(-1).mean()
        loss = imitation
        gt = latent_sq_error(pred, z[:, L:]).sum(-1).mean()
        if self.hparams.gt_weight:
            loss = loss + self.hparams.gt_weight * gt
        return {"loss": loss, "imitation": imitation, "gt": gt, "z": z, "c": c}

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        out = self.losses(batch)
        B = batch.batch_size[0]
        self.log_dict({f"train/{k}": out[k] for k in ("loss", "imitation", "gt")}, batch_size=B)
        self.log("train_loss", out["loss"], prog_bar=True, logger=False, batch_size=B)
        return out["loss"]

    def on_validation_epoch_start(self) -> None:
        self._val = {}

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        out = self.losses(batch)
        B = batch.batch_size[0]
        self.log_dict({f"val/{k}": out[k] for k in ("loss", "imitation", "gt")}, batch_size=B)
        z, c, L = out["z"], out["c"], self.full.context
        draft = self.draft.rollout(z[:, :L], c[:, :-1])  # (B, H, d)
        full = self.full.predictor.rollout(z[:, :L], c[:, :-1])
        e_gt = latent_sq_error(draft, z[:, L:]).mean(0)  # (H,)
        e_full = latent_sq_error(draft, full).mean(0)
        one_step = (draft[:, 0] - z[:, L]).norm(dim=-1)  # e_t of the draft-error safeguard
        log = {"val/one_step_err": one_step.mean(), "val/latent_mse": e_gt.mean(),
               "val/latent_mse_vs_full": e_full.mean()}  # fmt: skip
        for k in range(draft.shape[1]):
            log[f"val/latent_mse_h{k + 1}"] = e_gt[k]
            log[f"val/latent_mse_vs_full_h{k + 1}"] = e_full[k]
        self.log_dict(log, batch_size=B)
        labels = batch.get(keys.TACTILE)[:, L:] > self.full.hparams.contact_threshold
        h = contact_histogram(self.full.decode_contacts(draft), labels)
        self._val["hist"] = self._val["hist"] + h if "hist" in self._val else h

    def on_validation_epoch_end(self) -> None:
        if "hist" in self._val:
            self.log("val/contact_f1", torch.tensor(f1_from_histogram(self._val["hist"])))

    def configure_optimizers(self):
        return torch.optim.AdamW(
            self.draft.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["tactic"] = {"model": type(self).__name__, "format": CHECKPOINT_FORMAT}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        check_checkpoint(checkpoint, type(self).__name__, self.hparams, _NON_ARCH)
