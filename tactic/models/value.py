"""Goal-conditioned IQL terminal value in latent space (paper Appendix F).

Offline transitions ``(z_t, u_t, z_{t+1}, z_g, r_t = -l_t, d_t)`` come from frozen encoders.
Features ``x = [z, z_g, z_g - z]``. Double Q, an expectile value ``V`` (tau = 0.7) with a
Polyak-averaged target ``V_bar`` (0.005), TD targets ``r + gamma (1 - d) V_bar(x')``
(gamma = 0.99), and an advantage-weighted regression actor (beta = 3, exponentiated
advantage clipped). All networks: 2-layer MLPs, ReLU, dropout 0.1; AdamW lr 3e-4.

At planning time the terminal term ``-lambda_V V(z_hat_{t+H}, z_g)`` (lambda_V = 0.1) is
added to the MPPI cost (:func:`value_terminal_cost`).

Progress heads (paper, Appendix "Progress Variables and Subgoals"): with ``progress_dim`` > 0 a
head ``xi(z)`` regresses the dataset's progress variables, so that at test time the progress of
an observation is predicted from its latent (:meth:`GoalConditionedIQL.predict_progress`) and
the active subgoal advances with :func:`advance_subgoal`, without the markers that labelled the
data.

Written plainly rather than with torchrl's ``IQLLoss``: that loss expects an actor with a
distribution output and observation keys of an environment; the paper's critic is a
goal-conditioned latent one with a target *value* network.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from torch import nn

from tactic.models.heads import mlp
from tactic.models.world_model import read_checkpoint
from tactic.pretrained import PretrainedMixin

VALUE_FORMAT = 1  # bump when a change makes old value checkpoints unloadable

# transition batch keys
Z, ACTION, Z_NEXT, Z_GOAL, REWARD, DONE = "z", "action", "z_next", "z_goal", "reward", "done"


def expectile_loss(diff: torch.Tensor, tau: float) -> torch.Tensor:
    """IQL's asymmetric L2: mean of ``|tau - 1(diff < 0)| diff^2`` with ``diff = q - v``."""
    weight = torch.where(diff < 0, 1.0 - tau, tau)
    return (weight * diff.square()).mean()


def goal_features(z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
    """``[z, z_g, z_g - z]`` (..., 3 d)."""
    z_goal = z_goal.expand_as(z)
    return torch.cat([z, z_goal, z_goal - z], -1)


class GoalConditionedIQL(PretrainedMixin, pl.LightningModule):
    """IQL critic (+ AWR actor) on latent transitions; ``value(z, z_g)`` for planning.

    Args:
        latent_dim: d_z of the encoder.
        action_dim: n, joint velocities.
        hidden: MLP width.
        dropout: p, all networks.
        tau: expectile of the value regression.
        gamma: discount.
        polyak: target value update rate alpha.
        lr: AdamW learning rate.
        beta_awr: AWR temperature.
        max_weight: clip of the exponentiated advantage.
    """

    def __init__(
        self,
        latent_dim: int = 384,
        action_dim: int = 7,
        hidden: int = 256,
        dropout: float = 0.1,  # p
        tau: float = 0.7,  # tau, expectile
        gamma: float = 0.99,  # gamma
        polyak: float = 0.005,  # alpha, target update
        lr: float = 3e-4,  # AdamW
        beta_awr: float = 3.0,  # beta_AWR
        max_weight: float = 100.0,  # clip of exp(beta A)
        progress_dim: int = 0,  # d_g: > 0 adds the progress heads xi(z), trained with MSE
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.progress = ProgressHead(latent_dim, progress_dim) if progress_dim else None
        d, h = 3 * latent_dim, (hidden, hidden)  # every network: two hidden layers + dropout
        self.q1 = mlp(d + action_dim, h, 1, dropout)
        self.q2 = mlp(d + action_dim, h, 1, dropout)
        self.v = mlp(d, h, 1, dropout)
        self.v_target = copy.deepcopy(self.v).requires_grad_(False)
        self.actor = mlp(d, h, action_dim, dropout)
        self.automatic_optimization = False

    # ---------------------------------------------------------------- checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["tactic_value_format"] = VALUE_FORMAT

    @classmethod
    def load(
        cls, path: str | Path, latent_dim: int | None = None, map_location: Any = "cpu"
    ) -> GoalConditionedIQL:
        """Load a value checkpoint (weights-only) in eval mode, checking format and latent size.

        Raises:
            FileNotFoundError, IsADirectoryError: ``path`` is missing or a directory.
            ValueError: an empty or unreadable file, another checkpoint format, or a latent
                size that does not match the world model it will score (``latent_dim``).
            pickle.UnpicklingError: the file would run code when unpickled (refused).
        """
        ckpt = read_checkpoint(path, "value checkpoint", map_location)
        fmt = ckpt.get("tactic_value_format")
        if fmt != VALUE_FORMAT:
            raise ValueError(
                f"{path}: value checkpoint format {fmt}, this code reads "
                f"{VALUE_FORMAT}; retrain with configs/maze/value_iql.yaml"
            )
        hp = ckpt["hyper_parameters"]
        if latent_dim is not None and hp["latent_dim"] != latent_dim:
            raise ValueError(
                f"{path}: value trained on latents of size {hp['latent_dim']}, "
                f"the world model produces {latent_dim}"
            )
        model = cls(**{k: v for k, v in hp.items() if not k.startswith("_")})
        model.load_state_dict(ckpt["state_dict"])
        return model.eval()

    # ---------------------------------------------------------------- inference
    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """V(z, z_g) (...) : estimated reward-to-go (higher is better)."""
        return self.v(goal_features(z, z_goal))[..., 0]

    def q_values(self, z, z_goal, u) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([goal_features(z, z_goal), u], -1)
        return self.q1(x)[..., 0], self.q2(x)[..., 0]

    def policy(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """The AWR actor's action (..., n)."""
        return self.actor(goal_features(z, z_goal))

    def predict_progress(self, z: torch.Tensor) -> torch.Tensor:
        """Progress variables xi predicted from latents: (..., d_z) -> (..., d_g).

        What subgoal switching reads at test time (:func:`advance_subgoal`), where the
        measured progress of the dataset is not available.

        Raises:
            ValueError: the model was built without progress heads (``progress_dim`` = 0).
        """
        if self.progress is None:
            raise ValueError("this value model has no progress heads (progress_dim=0)")
        return self.progress(z)

    # ---------------------------------------------------------------- losses
    def losses(self, batch: dict) -> dict[str, torch.Tensor]:
        h = self.hparams
        z, u, zn, zg = batch[Z], batch[ACTION], batch[Z_NEXT], batch[Z_GOAL]
        r, d = batch[REWARD].reshape(-1), batch[DONE].reshape(-1).float()
        with torch.no_grad():
            target = r + h.gamma * (1 - d) * self.v_target(goal_features(zn, zg))[..., 0]
            q_min = torch.minimum(*self.q_values(z, zg, u))
        q1, q2 = self.q_values(z, zg, u)
        loss_q = (q1 - target).square().mean() + (q2 - target).square().mean()
        v = self.value(z, zg)
        loss_v = expectile_loss(q_min - v, h.tau)
        with torch.no_grad():
            weight = torch.exp(h.beta_awr * (q_min - v)).clamp(max=h.max_weight)
        loss_pi = (weight * (self.policy(z, zg) - u).square().sum(-1)).mean()
        out = {"loss_q": loss_q, "loss_v": loss_v, "loss_pi": loss_pi, "v_mean": v.mean()}
        if self.progress is not None and "progress" in batch:
            out["loss_progress"] = (self.progress(z) - batch["progress"]).square().mean()
        return out

    def training_step(self, batch, batch_idx):
        opt_q, opt_v, opt_pi = self.optimizers()
        out = self.losses(batch)
        pi_loss = out["loss_pi"] + out.get("loss_progress", 0.0)
        for opt, loss in ((opt_q, out["loss_q"]), (opt_v, out["loss_v"]), (opt_pi, pi_loss)):
            opt.zero_grad()
            self.manual_backward(loss)
            opt.step()
        self.update_target()
        self.log_dict({f"train/{k}": v.detach() for k, v in out.items()}, prog_bar=False)
        return out["loss_q"]

    def validation_step(self, batch, batch_idx):
        out = self.losses(batch)
        self.log_dict({f"val/{k}": v for k, v in out.items()})

    @torch.no_grad()
    def update_target(self) -> None:
        a = self.hparams.polyak
        for p, pt in zip(self.v.parameters(), self.v_target.parameters(), strict=True):
            pt.mul_(1 - a).add_(a * p)

    def configure_optimizers(self):
        lr = self.hparams.lr
        return [
            torch.optim.AdamW(list(self.q1.parameters()) + list(self.q2.parameters()), lr=lr),
            torch.optim.AdamW(self.v.parameters(), lr=lr),
            torch.optim.AdamW(
                list(self.actor.parameters())
                + (list(self.progress.parameters()) if self.progress is not None else []),
                lr=lr,
            ),
        ]


class ProgressHead(nn.Module):
    """Predicts the dataset's progress variables xi (..., d_g) from z (..., d_z).

    Two hidden ReLU layers of width ``hidden``, trained with MSE against the labelled xi.
    """

    def __init__(self, latent_dim: int, progress_dim: int, hidden: int = 128) -> None:
        super().__init__()
        # dropout 0 keeps the Dropout layers (and the state-dict keys of shipped checkpoints)
        self.net = mlp(latent_dim, (hidden, hidden), progress_dim, dropout=0.0)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)


def advance_subgoal(xi: torch.Tensor, subgoals: torch.Tensor, g: int, delta: float) -> int:
    """Subgoal switching: move to ``g + 1`` when ``||xi - xi_g^(g)|| <= delta_xi``.

    At test time ``xi`` is the progress predicted from the current latent,
    ``value_model.predict_progress(z_t)``.

    Args:
        xi: (d_g,) current (measured or predicted) progress.
        subgoals: (G, d_g) ordered subgoals.
        g: active index.
        delta: threshold delta_xi.
    """
    if g < len(subgoals) - 1 and float((xi - subgoals[g]).norm()) <= delta:
        return g + 1
    return g


def value_terminal_cost(value_model: GoalConditionedIQL, lambda_v: float = 0.1):
    """MPPI terminal term ``-lambda_V V(z_hat_{t+H}, z_g)`` as ``fn(z_end (N, d), z_g) -> (N,)``.

    V estimates reward-to-go; MPPI minimises cost, hence the minus sign.
    """

    @torch.no_grad()
    def cost(z_end: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        value_model.eval()
        return -lambda_v * value_model.value(z_end, z_goal)

    return cost


class LatentTransitionDataModule(pl.LightningDataModule):
    """Offline transitions in latent space from a dataset's expert episodes (Appendix F).

    Every row is encoded once by the frozen world-model encoder. For an expert episode with
    rows 0..T (row T reached the goal), transitions are ``(z_t, a_t, z_{t+1}, z_g, r_t,
    d_t)`` with ``z_g = z_T`` (the episode's goal observation), reward
    ``r_t = -l_t = -(xi_{t+1} / reward_scale)^2`` from the progress variable
    ``xi`` = end-effector distance to the goal, and ``d_t = 1`` on the last, successful step.
    The progress variables of every row are served too, for the progress heads.

    Args:
        root: dataset directory (``tactic collect``).
        world_model: path of the trained world-model checkpoint (its encoder is frozen).
        batch_size: transitions per batch.
        val_fraction: fraction of expert episodes held out.
        reward_scale: m; distances are measured in units of it in the reward.
        seed: split seed.
    """

    def __init__(
        self,
        root: str,
        world_model: str,
        batch_size: int = 256,
        val_fraction: float = 0.1,
        reward_scale: float = 0.1,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.root, self.world_model_path = root, world_model
        self.batch_size, self.val_fraction = batch_size, val_fraction
        self.reward_scale, self.seed = reward_scale, seed
        self._data: dict[str, dict[str, torch.Tensor]] | None = None
        from tactic.models import WorldModel

        self._world = WorldModel.load(world_model)
        self._latent_dim = self._world.latent_dim

    @property
    def latent_dim(self) -> int:
        return self._latent_dim

    @torch.no_grad()
    def _encode(self, td, chunk: int = 128) -> torch.Tensor:
        from tactic import keys

        obs = td.select(keys.OBS)
        return torch.cat(
            [
                self._world.encode(obs[i : i + chunk].to_tensordict())
                for i in range(0, td.shape[0], chunk)
            ]
        )

    def setup(self, stage: str | None = None) -> None:
        if self._data is not None:
            return
        from tactic import keys
        from tactic.data.schema import PROGRESS
        from tactic.data.storage import EpisodeStore

        store = EpisodeStore(self.root, kinds=("expert",))
        rng = torch.Generator().manual_seed(self.seed)
        order = torch.randperm(len(store), generator=rng).tolist()
        n_val = max(1, round(self.val_fraction * len(store))) if len(store) > 1 else 0
        split = {"val": order[:n_val], "train": order[n_val:]}
        self._data = {}
        for name, eps in split.items():
            parts: dict[str, list[torch.Tensor]] = {
                k: [] for k in (Z, ACTION, Z_NEXT, Z_GOAL, REWARD, DONE)
            }
            parts["progress"] = []
            for i in eps:
                td = store[i]
                z = self._encode(td)  # (T+1, d)
                T = z.shape[0] - 1
                xi = td.get(PROGRESS).float()  # (T+1, d_g)
                success = bool(td.get(keys.TERMINATED)[-1].item())
                parts[Z].append(z[:-1])
                parts[ACTION].append(td.get(keys.ACTION)[:-1].float())
                parts[Z_NEXT].append(z[1:])
                parts[Z_GOAL].append(z[-1:].expand(T, -1))
                parts[REWARD].append(-(xi[1:, 0] / self.reward_scale).square())
                done = torch.zeros(T)
                done[-1] = float(success)
                parts[DONE].append(done)
                parts["progress"].append(xi[:-1])
            self._data[name] = {k: torch.cat(v) if v else torch.zeros(0) for k, v in parts.items()}

    def _loader(self, split: str, shuffle: bool):
        from torch.utils.data import DataLoader

        data = self._data[split]
        n = len(data[Z])
        return DataLoader(
            range(n),
            batch_size=self.batch_size,
            shuffle=shuffle,
            collate_fn=lambda idx: {k: v[idx] for k, v in data.items()},
        )

    def train_dataloader(self):
        return self._loader("train", True)

    def val_dataloader(self):
        return self._loader("val", False)
