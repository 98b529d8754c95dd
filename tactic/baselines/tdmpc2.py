"""TD-MPC2 (Hansen et al., 2024), trained offline on our episodes, as the ``tdmpc2`` controller.

The paper's baseline B4. The learning and planning pieces are torchrl's own classes:
:class:`torchrl.modules.WorldModel` (encoder, latent dynamics, reward head),
:class:`torchrl.modules.TdMpc2QEnsemble` (distributional Q ensemble with target copies,
two members sampled for targets), torchrl's TD-MPC2 policy prior, :class:`torchrl.objectives.
TdMpc2Loss` (latent consistency + two-hot reward and value cross-entropies over a
rho-discounted horizon, plus the policy objective) and :class:`torchrl.modules.TdMpc2Planner`
(MPPI in the latent space with policy-prior trajectories). What is ours:

- the encoder in front of the SimNorm latent: :class:`~tactic.baselines.offline.
  OfflineObservationEncoder` (TD-MPC2's CNN on RGB-D + proximity mask, our taxel CoordConv
  net and proprio MLP, the goal) followed by TD-MPC2's encoder MLP and SimNorm;
- offline training as a LightningModule (:class:`TDMPC2`) on
  :class:`~tactic.baselines.offline.SequenceDataModule` sequences with relabelled rewards;
- the controller (:class:`TDMPC2Controller`, registered as ``tdmpc2``): actions are joint
  velocities normalised by the robot's limits, ``u = a * qd_max`` with ``a`` in [-1, 1].

Where the hyper-parameters differ from the authors' and why: docs/baselines.md.

Examples:
    >>> import torch
    >>> from tactic.baselines.tdmpc2 import TDMPC2
    >>> m = TDMPC2(n_taxels=4, image_size=None, qd_max=[1.0] * 7, latent_dim=16, enc_dim=32,
    ...            mlp_dim=32, num_bins=11, tactile_dim=8, proprio_dim=8)
    >>> ctrl = m.controller(num_samples=32, num_elites=4, num_pi_trajs=4, iterations=2)
    >>> from tensordict import TensorDict
    >>> from tactic import keys
    >>> td = TensorDict({keys.Q: torch.zeros(7), keys.QD: torch.zeros(7),
    ...     keys.TACTILE: torch.zeros(4), keys.EE_POS: torch.zeros(3),
    ...     keys.EE_QUAT: torch.tensor([1.0, 0, 0, 0]), keys.GOAL_POS: torch.ones(3),
    ...     keys.GOAL_QUAT: torch.tensor([1.0, 0, 0, 0])}, [])
    >>> ctrl.reset()
    >>> ctrl(td)["action"].shape
    torch.Size([7])
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import lightning.pytorch as pl
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import Tensor, nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import SimplicialNormalization, TdMpc2Planner, TdMpc2QEnsemble, WorldModel
from torchrl.modules.models.tdmpc2 import _TdMpc2PolicyPrior
from torchrl.objectives import TdMpc2Loss

from tactic import keys
from tactic.baselines.offline import (
    ObservationLayout,
    OfflineCheckpointMixin,
    OfflineObservationEncoder,
    load_for_task,
)
from tactic.envs.task import TaskSpec
from tactic.planners.controller import CONTROLLERS

log = logging.getLogger(__name__)

# TensorDict keys of the TD-MPC2 modules (their own namespace: "observation" is ours, nested)
PACKED = "tdmpc2_obs"  # (..., layout.dim) flat observation (ObservationLayout)
LATENT = "latent"  # (..., latent_dim) SimNorm latent z
REWARD_LOGITS = "reward_logits"  # (..., num_bins)
POLICY_OUT = ["action", "pi_mean", "pi_log_std", "pi_entropy", "pi_scaled_entropy"]

# hyper-parameters that do not change the module structure (may differ on load)
_NON_ARCH = frozenset({
    "qd_std", "discount", "rho", "consistency_coef", "reward_coef", "value_coef",
    "entropy_coef", "lr", "enc_lr_scale", "grad_clip_norm", "tau", "reward_config",
    "iterations", "num_samples", "num_elites", "num_pi_trajs", "min_std", "max_std",
    "temperature", "shift",
})  # fmt: skip


def tdmpc2_mlp(
    in_dim: int, hidden: Sequence[int], out_dim: int, out_act: nn.Module | None = None,
    dropout: float = 0.0,
) -> nn.Sequential:  # fmt: skip
    """TD-MPC2's MLP: (Linear, LayerNorm, Mish) per hidden layer, dropout after the first;
    then Linear, and with ``out_act`` LayerNorm + ``out_act`` (e.g. SimNorm)."""
    layers: list[nn.Module] = []
    d = in_dim
    for i, h in enumerate(hidden):
        layers += [nn.Linear(d, h)]
        if i == 0 and dropout:
            layers += [nn.Dropout(dropout)]
        layers += [nn.LayerNorm(h), nn.Mish()]
        d = h
    layers += [nn.Linear(d, out_dim)]
    if out_act is not None:
        layers += [nn.LayerNorm(out_dim), out_act]
    for m in layers:
        if isinstance(m, nn.Linear):  # TD-MPC2's initialisation
            nn.init.trunc_normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)
    return nn.Sequential(*layers)


class _Concat(nn.Module):
    """``net(cat(inputs, -1))``: a TensorDictModule with several in_keys passes them apart."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, *xs: Tensor) -> Tensor:
        return self.net(torch.cat(xs, dim=-1))


class TDMPC2(OfflineCheckpointMixin, pl.LightningModule):
    """Offline TD-MPC2 with our observation encoder in front of its SimNorm latent.

    Trained with manual optimisation, one step per batch as in the reference: the model
    (encoder, dynamics, reward, Q ensemble) on TdMpc2Loss's model loss, then the policy prior
    on its actor loss from the detached latents, then a Polyak update of the target Qs.

    Args:
        n_taxels, image_size, qd_std: linked from the DataModule by ``tactic fit``
            (``image_size`` None: a model without images).
        qd_max: (n,) joint speed limits, rad/s; actions are ``u / qd_max`` in [-1, 1]
            (linked from :class:`~tactic.baselines.offline.SequenceDataModule`).
        horizon: H, the training sequence length and the planning horizon.
        latent_dim, enc_dim, mlp_dim, simnorm_dim, num_q, num_bins, vmin, vmax, dropout:
            TD-MPC2's architecture (``vmin``/``vmax``: symlog support of the two-hot bins).
        image_channels, tactile_dim, proprio_dim, shift: our observation encoder.
        discount, rho, *_coef, log_std_min/max: TD-MPC2's objective.
        lr, enc_lr_scale, grad_clip_norm, tau: optimisation (Adam) and target update.
        iterations, num_samples, num_elites, num_pi_trajs, min_std, max_std, temperature:
            the planner (TD-MPC2's MPPI).
        reward_config: the reward weights the data was relabelled with (a record only).
    """

    NON_ARCH = _NON_ARCH  # hyper-parameters that may differ on load

    def __init__(
        self,
        n_taxels: int | None = None,
        image_size: tuple[int, int] | None = None,
        qd_max: list[float] | None = None,  # rad/s
        qd_std: list[float] | None = None,  # rad/s
        horizon: int = 3,  # H
        latent_dim: int = 128,
        enc_dim: int = 256,
        mlp_dim: int = 256,
        simnorm_dim: int = 8,
        num_q: int = 5,
        num_bins: int = 101,
        vmin: float = -10.0,
        vmax: float = 10.0,
        dropout: float = 0.01,
        image_channels: int = 32,
        tactile_dim: int = 48,
        proprio_dim: int = 48,
        shift: int = 4,  # px
        discount: float = 0.99,  # gamma
        rho: float = 0.5,  # rho
        consistency_coef: float = 20.0,
        reward_coef: float = 0.1,
        value_coef: float = 0.1,
        entropy_coef: float = 1e-4,
        log_std_min: float = -10.0,
        log_std_max: float = 2.0,
        lr: float = 3e-4,
        enc_lr_scale: float = 0.3,
        grad_clip_norm: float = 20.0,
        tau: float = 0.01,
        iterations: int = 6,
        num_samples: int = 512,
        num_elites: int = 64,
        num_pi_trajs: int = 24,
        min_std: float = 0.05,
        max_std: float = 2.0,
        temperature: float = 0.5,
        reward_config: dict | None = None,
    ) -> None:
        super().__init__()
        if n_taxels is None or qd_max is None:
            raise ValueError(
                "TDMPC2 needs n_taxels and qd_max (the robot's taxels and joint speed limits); "
                "`tactic fit` links them from tactic.baselines.offline.SequenceDataModule"
            )
        self.save_hyperparameters()
        self.automatic_optimization = False
        n_dof = len(qd_max)
        self.register_buffer("qd_max", torch.tensor(qd_max, dtype=torch.float32))
        self.layout = ObservationLayout(n_dof, n_taxels, tuple(image_size) if image_size else None)
        obs_enc = OfflineObservationEncoder(
            self.layout, image_channels, tactile_dim, proprio_dim, qd_std, shift
        )
        simnorm = SimplicialNormalization(simnorm_dim)
        encoder = TensorDictModule(
            nn.Sequential(obs_enc, tdmpc2_mlp(obs_enc.out_dim, [enc_dim], latent_dim, simnorm)),
            in_keys=[PACKED], out_keys=[LATENT],
        )  # fmt: skip
        dynamics = TensorDictModule(
            _Concat(tdmpc2_mlp(latent_dim + n_dof, [mlp_dim, mlp_dim], latent_dim,
                               SimplicialNormalization(simnorm_dim))),
            in_keys=[LATENT, "action"], out_keys=[("next", LATENT)],
        )  # fmt: skip
        reward_net = tdmpc2_mlp(latent_dim + n_dof, [mlp_dim, mlp_dim], num_bins)
        nn.init.zeros_(reward_net[-1].weight)  # TD-MPC2: reward and Q heads start at zero
        reward = TensorDictModule(
            _Concat(reward_net), in_keys=[LATENT, "action"], out_keys=[("next", REWARD_LOGITS)]
        )
        world_model = WorldModel(encoder, dynamics, reward)
        q_nets = [
            tdmpc2_mlp(latent_dim + n_dof, [mlp_dim, mlp_dim], num_bins, dropout=dropout)
            for _ in range(num_q)
        ]
        for q in q_nets:
            nn.init.zeros_(q[-1].weight)
        q_ensemble = TdMpc2QEnsemble(
            q_nets, num_bins=num_bins, vmin=vmin, vmax=vmax, in_keys=[LATENT, "action"]
        )
        policy = TensorDictModule(
            _TdMpc2PolicyPrior(tdmpc2_mlp(latent_dim, [mlp_dim, mlp_dim], 2 * n_dof),
                               log_std_min, log_std_max),
            in_keys=[LATENT], out_keys=POLICY_OUT,
        )  # fmt: skip
        # the loss owns the three components (one copy of each in the state dict)
        self.loss = TdMpc2Loss(
            world_model, policy, q_ensemble, horizon=horizon, discount=discount, rho=rho,
            consistency_coef=consistency_coef, reward_coef=reward_coef,
            value_coef=value_coef, entropy_coef=entropy_coef, observation_key=PACKED,
        )  # fmt: skip
        self.loss.loss_mask_key = None  # every transition of a sequence is a real one

    # ------------------------------------------------------------------ components
    @property
    def world_model(self) -> WorldModel:
        return self.loss.world_model

    @property
    def policy_prior(self) -> TensorDictModule:
        return self.loss.policy_prior

    @property
    def q_ensemble(self) -> TdMpc2QEnsemble:
        return self.loss.q_ensemble

    @property
    def n_dof(self) -> int:
        return int(self.qd_max.numel())

    def sample(self, batch: TensorDictBase) -> TensorDict:
        """A (B, H + 1) sequence batch (SequenceDataModule) -> TdMpc2Loss's (B, H) sample.

        Observations are packed (``PACKED``), actions normalised by ``qd_max`` into [-1, 1].
        """
        h = self.hparams.horizon
        if batch.batch_size[-1] != h + 1:
            raise ValueError(f"expected sequences of H + 1 = {h + 1} rows, got {batch.batch_size}")
        x = self.layout.pack(batch)  # (B, H + 1, D)
        a = (batch.get(keys.ACTION) / self.qd_max).clamp(-1.0, 1.0)  # (B, H + 1, n)
        bs = batch.batch_size[:-1]
        return TensorDict(
            {
                PACKED: x[..., :h, :],
                "action": a[..., :h, :],
                "next": {
                    PACKED: x[..., 1:, :],
                    "reward": batch.get(keys.REWARD)[..., :h, :],
                    "terminated": batch.get(keys.TERMINATED)[..., :h, :],
                },
            },
            batch_size=(*bs, h),
        )

    # ------------------------------------------------------------------ training
    def configure_optimizers(self):
        hp = self.hparams
        enc = list(self.world_model.encoder.parameters())
        enc_ids = {id(p) for p in enc}
        rest = [
            p for m in (self.world_model, self.q_ensemble) for p in m.parameters()
            if id(p) not in enc_ids
        ]  # fmt: skip
        model_opt = torch.optim.Adam(
            [{"params": enc, "lr": hp.lr * hp.enc_lr_scale}, {"params": rest}], lr=hp.lr
        )
        pi_opt = torch.optim.Adam(self.policy_prior.parameters(), lr=hp.lr, eps=1e-5)
        return [model_opt, pi_opt]

    def losses(self, batch: TensorDictBase) -> tuple[Tensor, TensorDict]:
        """Model loss and its components on one sequence batch."""
        return self.loss.model_loss(self.sample(batch))

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        hp = self.hparams
        model_opt, pi_opt = self.optimizers()
        loss, meta = self.losses(batch)
        model_opt.zero_grad()
        self.manual_backward(loss)
        params = [p for g in model_opt.optimizer.param_groups for p in g["params"]]
        gnorm = torch.nn.utils.clip_grad_norm_(params, hp.grad_clip_norm)
        model_opt.step()
        pi_loss, pi_meta = self.loss.actor_loss_from_latents(meta.get("actor_latents"))
        pi_opt.zero_grad()
        self.manual_backward(pi_loss)
        torch.nn.utils.clip_grad_norm_(self.policy_prior.parameters(), hp.grad_clip_norm)
        pi_opt.step()
        self.q_ensemble.soft_update_target(hp.tau)
        bsz = batch.batch_size[0]
        self.log_dict(
            {
                "train/loss": loss.detach(),
                "train/consistency": meta.get("loss_consistency"),
                "train/reward": meta.get("loss_reward"),
                "train/value": meta.get("loss_value"),
                "train/pi_loss": pi_loss.detach(),
                "train/pi_scale": pi_meta.get("pi_scale").squeeze(),
                "train/grad_norm": gnorm,
            },
            prog_bar=False, batch_size=bsz,
        )  # fmt: skip
        self.log("loss", loss.detach(), prog_bar=True, batch_size=bsz, logger=False)
        return loss.detach()

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        loss, meta = self.losses(batch)
        bsz = batch.batch_size[0]
        self.log_dict(
            {
                "val/loss": loss,
                "val/consistency": meta.get("loss_consistency"),
                "val/reward": meta.get("loss_reward"),
                "val/value": meta.get("loss_value"),
            },
            prog_bar=True, batch_size=bsz,
        )  # fmt: skip

    # ------------------------------------------------------------------ planning
    def planner(self, **overrides: Any) -> TdMpc2Planner:
        """torchrl's TD-MPC2 planner on this model; keywords override the planning settings."""
        hp = self.hparams
        cfg = {
            k: hp[k]
            for k in ("iterations", "num_samples", "num_elites", "num_pi_trajs", "min_std",
                      "max_std", "temperature", "discount", "horizon")
        }  # fmt: skip
        cfg.update(overrides)
        return TdMpc2Planner(
            self.world_model, self.policy_prior, self.q_ensemble, observation_key=PACKED,
            action_dim=self.n_dof, **cfg,
        )  # fmt: skip

    def controller(self, seed: int = 0, **planner_overrides: Any) -> TDMPC2Controller:
        """The closed-loop :class:`TDMPC2Controller` of this model."""
        return TDMPC2Controller(self, seed=seed, **planner_overrides)


class TDMPC2Controller(TensorDictModuleBase):
    """TD-MPC2's latent MPPI as a :class:`~tactic.planners.interfaces.Controller`.

    Reads the packed observation's entries (``model.layout``), plans with torchrl's
    :class:`~torchrl.modules.TdMpc2Planner` (warm-started from the previous step's mean), and
    writes ``keys.ACTION`` = ``a * qd_max`` (n,) float32 rad/s, inside the joint speed
    limits. Its random draws come from its own generator state, seeded by ``seed`` at every
    :meth:`reset`, so an episode's actions do not depend on the caller's RNG use.

    Args:
        model: a trained :class:`TDMPC2` (put in eval mode).
        seed: planner seed.
        **planner_overrides: planning settings other than the model's.
    """

    needs_goal_observation = False
    out_keys = [keys.ACTION]

    def __init__(self, model: TDMPC2, seed: int = 0, **planner_overrides: Any) -> None:
        super().__init__()
        self.model = model.eval()
        self.planner = model.planner(**planner_overrides).eval()
        self.in_keys = [k for k, _ in model.layout.entries]
        self.seed = seed
        self.reset()

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Start an episode: no warm start, the planner's generator re-seeded."""
        self._prev_mean: Tensor | None = None
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self._rng = torch.get_rng_state()

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        x = self.model.layout.pack(td.select(*self.in_keys))  # (..., D)
        h, n = self.planner.horizon, self.planner.action_dim
        plan_td = TensorDict({PACKED: x}, batch_size=x.shape[:-1])
        plan_td.set("is_init", torch.full(x.shape[:-1], self._prev_mean is None))
        if self._prev_mean is not None:
            plan_td.set(self.planner.prev_mean_key, self._prev_mean)
        else:
            plan_td.set(self.planner.prev_mean_key, torch.zeros(*x.shape[:-1], h, n))
        with (
            torch.random.fork_rng(devices=[]),
            torch.inference_mode(),
            set_exploration_type(ExplorationType.DETERMINISTIC),
        ):
            torch.set_rng_state(self._rng)
            out = self.planner(plan_td)
            self._rng = torch.get_rng_state()
        self._prev_mean = out.get(("next", self.planner.prev_mean_key)).clone()
        a = out.get(self.planner.action_key).clamp(-1.0, 1.0)
        u = a * self.model.qd_max  # (..., n) rad/s, |u_i| <= qd_max_i
        if not torch.isfinite(u).all():
            raise FloatingPointError(f"tdmpc2: non-finite action {u}")
        td.set(keys.ACTION, u.to(torch.float32).to(td.device))
        return td


@CONTROLLERS.register(
    "tdmpc2", description="TD-MPC2 (offline, torchrl) planning in its latent space",
    uses_images=True, checkpoint_roles={"tdmpc2": ("tdmpc2",)},  # hashed into provenance
)  # fmt: skip
def build_tdmpc2(
    task: TaskSpec | None = None,
    tdmpc2: str | None = None,
    seed: int = 0,
    num_samples: int | None = None,
    num_elites: int | None = None,
    num_pi_trajs: int | None = None,
    iterations: int | None = None,
) -> TDMPC2Controller:
    """``tdmpc2``: the TD-MPC2 checkpoint (explicit path, else the shipped one) as a controller.

    The checkpoint must match the task's robot (joint count, speed limits) and skin. The
    planning settings are the checkpoint's (TD-MPC2's: 512 samples, 64 elites, 24 policy
    trajectories, 6 iterations) unless given here.

    Raises:
        FileNotFoundError: no checkpoint (the message says where it was looked for and how
            to train one: ``tactic fit --config configs/maze/tdmpc2.yaml``).
        ValueError: the checkpoint was trained for another robot or skin.
    """
    model = load_for_task(TDMPC2, tdmpc2, "tdmpc2", task)
    given = {"num_samples": num_samples, "num_elites": num_elites,
             "num_pi_trajs": num_pi_trajs, "iterations": iterations}  # fmt: skip
    overrides = {k: v for k, v in given.items() if v is not None}
    return model.controller(seed=seed, **overrides)


# the CPU planning budget of `tdmpc2-cpu` (docs/baselines.md gives the latency of both)
CPU_PLAN = {"num_samples": 128, "num_elites": 16, "num_pi_trajs": 8, "iterations": 2}


@CONTROLLERS.register(
    "tdmpc2-cpu",
    description="TD-MPC2 with a CPU planning budget (128 samples, 16 elites, 2 iterations)",
    uses_images=True,
    checkpoint_roles={"tdmpc2": ("tdmpc2",)},
)
def build_tdmpc2_cpu(
    task: TaskSpec | None = None, tdmpc2: str | None = None, seed: int = 0
) -> TDMPC2Controller:
    """``tdmpc2-cpu``: :func:`build_tdmpc2` with :data:`CPU_PLAN` (same checkpoint)."""
    return build_tdmpc2(task, tdmpc2, seed, **CPU_PLAN)


__all__ = ["TDMPC2", "TDMPC2Controller", "build_tdmpc2", "build_tdmpc2_cpu", "tdmpc2_mlp"]
