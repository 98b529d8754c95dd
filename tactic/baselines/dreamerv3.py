"""DreamerV3 (Hafner et al., 2023), trained offline on our episodes: the ``dreamerv3`` controller.

The paper's baseline B3. The learning pieces are torchrl 0.15's own DreamerV3 classes:
:class:`torchrl.modules.RSSMPriorV3` (block GRU, discrete latents with unimix),
:class:`torchrl.modules.RSSMPosteriorV3`, :class:`torchrl.modules.RSSMRolloutV3` (posterior
filtering of a sequence), :class:`torchrl.modules.RSSMStateEstimatorV3` (one filtering step at
control time), :class:`torchrl.modules.DreamerV3MLP` (RMS-norm SiLU heads),
:class:`torchrl.modules.DreamerV3ImageDecoder`, :class:`torchrl.modules.SymExpTwoHot`
(symlog / symexp two-hot reward and value), :class:`torchrl.envs.model_based.DreamerEnv`
(imagination), and the losses :class:`torchrl.objectives.DreamerV3ModelLoss` (dynamics /
representation KL with free nats, symlog reconstruction, two-hot reward, continuation),
:class:`torchrl.objectives.DreamerV3ActorLoss` (REINFORCE on lambda-returns normalised by
their 5-95 % percentile span, entropy bonus), :class:`torchrl.objectives.DreamerV3ValueLoss`
(two-hot critic with slow-critic regulariser), composed by :class:`torchrl.objectives.
DreamerV3Loss` (with the replay-value term), optimised by torchrl's
:class:`~torchrl.trainers.algorithms.DreamerV3Optimizer` (adaptive gradient clipping, RMS
scaling, momentum). What is ours:

- the observation input: :class:`~tactic.baselines.offline.OfflineObservationEncoder`
  (proprio, taxels, RGB-D + proximity mask, goal) followed by a DreamerV3 MLP; the
  reference's CNN + symlog-MLP encoder does not take our packed multimodal observation;
- the decoders: a DreamerV3 MLP reconstructs the low-dimensional entries (q, qd, taxels,
  end-effector pose, goal) in symlog space, and torchrl's image decoder the 5-channel image
  (RGB / 255, depth / ``depth_max``, mask) by squared error, as the reference treats vector
  and image inputs;
- the bounded-normal actor head (:class:`BoundedNormalHead`, the reference's
  ``bounded_normal``: mean ``tanh(x)``, std in [min_std, max_std]);
- offline training as a LightningModule (:class:`DreamerV3`) on
  :class:`~tactic.baselines.offline.SequenceDataModule` sequences with relabelled rewards:
  the world model on the stored sequences, the actor-critic in imagination started from
  every posterior state of those sequences (no environment interaction);
- the controller (:class:`DreamerV3Controller`, registered as ``dreamerv3``): filters each
  observation through the posterior and outputs the actor's mode, ``u = a * qd_max``.

Sequences: a (B, H + 1) batch gives H RSSM steps; step t reads the action a_t and the next
observation o_{t+1}, predicts the reward r_t (relabelled from row t + 1) and the
continuation of o_{t+1}. Step 0 starts from a zero state (``is_init``), as the reference
does at an episode's first step, so a window's first row o_0 serves only as context of the
action. Where the hyper-parameters differ from the authors' and why: docs/baselines.md.

Examples:
    >>> import torch
    >>> from tactic.baselines.dreamerv3 import DreamerV3
    >>> m = DreamerV3(n_taxels=4, image_size=None, qd_max=[1.0] * 7, deter=32, hidden=16,
    ...               stoch=4, classes=4, units=16, layers=1, num_bins=15, tactile_dim=8,
    ...               proprio_dim=8, imag_horizon=3)
    >>> from tensordict import TensorDict
    >>> from tactic import keys
    >>> td = TensorDict({keys.Q: torch.zeros(7), keys.QD: torch.zeros(7),
    ...     keys.TACTILE: torch.zeros(4), keys.EE_POS: torch.zeros(3),
    ...     keys.EE_QUAT: torch.tensor([1.0, 0, 0, 0]), keys.GOAL_POS: torch.ones(3),
    ...     keys.GOAL_QUAT: torch.tensor([1.0, 0, 0, 0])}, [])
    >>> ctrl = m.controller()
    >>> ctrl.reset()
    >>> ctrl(td)["action"].shape
    torch.Size([7])
"""

from __future__ import annotations

import logging
from typing import Any

import lightning.pytorch as pl
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
    TensorDictSequential,
)
from torch import Tensor, nn
from torch.distributions import Independent, Normal
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import DreamerEnv
from torchrl.modules import (
    DreamerV3ImageDecoder,
    DreamerV3MLP,
    RSSMPosteriorV3,
    RSSMPriorV3,
    RSSMRolloutV3,
    RSSMStateEstimatorV3,
    SymExpTwoHot,
    WorldModelWrapper,
)
from torchrl.objectives import (
    DreamerV3ActorLoss,
    DreamerV3Loss,
    DreamerV3ModelLoss,
    DreamerV3ValueLoss,
    SoftUpdate,
)
from torchrl.objectives.utils import ValueEstimators
from torchrl.trainers.algorithms import DreamerV3Optimizer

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

# TensorDict keys of the DreamerV3 modules (torchrl's names; "observation" is ours, nested)
PACKED = "dreamer_obs"  # (..., layout.dim) flat observation (ObservationLayout)
EMBED = "encoded_latents"  # (..., units) observation embedding
STATE, BELIEF = "state", "belief"  # (..., stoch * classes) one-hot latents, (..., deter) GRU
VEC, VEC_RECO = "obs_vector", "reco_vector"  # (..., n_vec) low-dim targets / predictions
IMG, IMG_RECO = "obs_image", "reco_image"  # (..., 5, H, W) image targets / predictions
CONT_LOGIT, CONT_PROB = "continue_pred", "continuation"  # (..., 1)

# hyper-parameters that do not change the module structure (may differ on load)
_NON_ARCH = frozenset({
    "qd_std", "horizon", "imag_horizon", "lam", "return_horizon", "entropy_coef",
    "free_nats", "rep_coef", "dyn_coef", "reco_coef", "reward_coef", "cont_coef",
    "repval_coef", "slowreg", "slow_tau", "lr", "agc", "warmup_steps", "reward_config",
    "shift", "min_std", "max_std", "unimix",
})  # fmt: skip


class BoundedNormalHead(nn.Module):
    """DreamerV3's ``bounded_normal`` actor head: features -> (loc, scale), each (..., n).

    ``loc = tanh(m)`` in (-1, 1) and ``scale = (max_std - min_std) * sigmoid(s + 2) +
    min_std``, with ``(m, s)`` from a DreamerV3 MLP whose output layer is scaled by
    ``outscale`` (0.01: the initial policy is near zero mean, near max std).
    """

    def __init__(
        self, in_features: int, n: int, layers: int, units: int, min_std: float = 0.1,
        max_std: float = 1.0, outscale: float = 0.01,
    ) -> None:  # fmt: skip
        super().__init__()
        self.net = DreamerV3MLP(in_features, 2 * n, depth=layers, num_cells=units,
                                outscale=outscale)  # fmt: skip
        self.min_std, self.max_std = min_std, max_std

    def forward(self, *features: Tensor) -> tuple[Tensor, Tensor]:
        m, s = self.net(*features).chunk(2, dim=-1)
        scale = (self.max_std - self.min_std) * torch.sigmoid(s + 2.0) + self.min_std
        return torch.tanh(m), scale


class IndependentNormal(Independent):
    """A diagonal normal over the action vector (log-prob and entropy summed over it).

    ``deterministic_sample`` is the mean: the actor's mode, which the controller executes.
    """

    def __init__(self, loc: Tensor, scale: Tensor) -> None:
        super().__init__(Normal(loc, scale), 1, validate_args=False)

    @property
    def deterministic_sample(self) -> Tensor:
        return self.base_dist.loc


class _Sigmoid(nn.Module):
    def forward(self, x: Tensor) -> Tensor:
        return torch.sigmoid(x)


class DreamerV3(OfflineCheckpointMixin, pl.LightningModule):
    """Offline DreamerV3 with our observation encoder in front of its RSSM.

    One optimiser step per batch on the sum of DreamerV3Loss's terms (world model, actor,
    critic, replay value), as in the reference, then a Polyak update of the slow critic.

    Args:
        n_taxels, image_size, qd_std: linked from the DataModule by ``tactic fit``
            (``image_size`` None: a model without images).
        qd_max: (n,) joint speed limits, rad/s; actions are ``u / qd_max`` in [-1, 1].
        horizon: H, RSSM steps per training sequence (the DataModule serves H + 1 rows).
        deter, hidden, stoch, classes, blocks: the RSSM (belief width, GRU / head width,
            categoricals, classes per categorical, GRU blocks).
        units, layers: width and depth of the heads (reward and continuation: 1 layer).
        num_bins: two-hot bins of reward and value (symexp spaced over [-20, 20] symlog).
        unimix: uniform mixture of the latent categoricals.
        decode_images, dec_depth: reconstruct the images too, decoder channel base.
        image_channels, tactile_dim, proprio_dim, shift: our observation encoder.
        imag_horizon: imagination steps from each posterior state.
        lam, return_horizon: lambda of the lambda-return; horizon 1 / (1 - gamma) (the
            discount lives in the continuation targets, the reference's ``contdisc``).
        entropy_coef: eta, actor entropy bonus. min_std, max_std: actor std range.
        free_nats, dyn_coef, rep_coef, reco_coef, reward_coef, cont_coef, repval_coef:
            the world-model / replay-value loss weights. slowreg, slow_tau: slow critic.
        lr, agc, warmup_steps: DreamerV3Optimizer.
        reward_config: the reward weights the data was relabelled with (a record only).
    """

    NON_ARCH = _NON_ARCH  # hyper-parameters that may differ on load

    def __init__(
        self,
        n_taxels: int | None = None,
        image_size: tuple[int, int] | None = None,
        qd_max: list[float] | None = None,  # rad/s
        qd_std: list[float] | None = None,  # rad/s
        horizon: int = 16,  # T, RSSM steps per sequence
        deter: int = 512,
        hidden: int = 64,
        stoch: int = 32,
        classes: int = 4,
        blocks: int = 8,
        units: int = 64,
        layers: int = 3,
        num_bins: int = 255,
        unimix: float = 0.01,
        decode_images: bool = True,
        dec_depth: int = 4,
        image_channels: int = 32,
        tactile_dim: int = 48,
        proprio_dim: int = 48,
        shift: int = 4,  # px
        imag_horizon: int = 15,
        lam: float = 0.95,  # lambda
        return_horizon: float = 333.0,  # 1 / (1 - gamma)
        entropy_coef: float = 3e-4,  # eta
        min_std: float = 0.1,
        max_std: float = 1.0,
        free_nats: float = 1.0,
        dyn_coef: float = 1.0,  # beta_dyn
        rep_coef: float = 0.1,  # beta_rep
        reco_coef: float = 1.0,
        reward_coef: float = 1.0,
        cont_coef: float = 1.0,
        repval_coef: float = 0.3,
        slowreg: float = 1.0,
        slow_tau: float = 0.02,
        lr: float = 4e-5,
        agc: float = 0.3,
        warmup_steps: int = 1000,
        reward_config: dict | None = None,
    ) -> None:
        super().__init__()
        if n_taxels is None or qd_max is None:
            raise ValueError(
                "DreamerV3 needs n_taxels and qd_max (the robot's taxels and joint speed "
                "limits); `tactic fit` links them from tactic.baselines.offline.SequenceDataModule"
            )
        self.save_hyperparameters()
        n = len(qd_max)
        self.register_buffer("qd_max", torch.tensor(qd_max, dtype=torch.float32))
        size = tuple(image_size) if image_size else None
        self.layout = ObservationLayout(n, n_taxels, size)
        self.n_vec = sum(
            s[0] for k, s in self.layout.entries if k not in (keys.RGB, keys.DEPTH, keys.PROXIMITY)
        )
        self.decode_images = bool(decode_images and size is not None)
        feat = stoch * classes + deter  # (state, belief) concatenated

        # ---------------- world model
        obs_enc = OfflineObservationEncoder(self.layout, image_channels, tactile_dim,
                                            proprio_dim, qd_std, shift)  # fmt: skip
        self.depth_max = obs_enc.images.depth_max if obs_enc.images is not None else 2.0
        encoder = TensorDictModule(
            nn.Sequential(obs_enc, DreamerV3MLP(obs_enc.out_dim, None, depth=1, num_cells=units)),
            in_keys=[("next", PACKED)], out_keys=[("next", EMBED)],
        )  # fmt: skip
        prior_net = RSSMPriorV3(
            action_shape=(n,), action_dim=n, hidden_dim=hidden, rnn_hidden_dim=deter,
            num_categoricals=stoch, num_classes=classes, recurrent_model="block_gru",
            num_blocks=blocks, unimix=unimix,
        )  # fmt: skip
        posterior_net = RSSMPosteriorV3(
            hidden_dim=hidden, num_categoricals=stoch, num_classes=classes,
            rnn_hidden_dim=deter, obs_embed_dim=units, use_rms_norm=True, unimix=unimix,
        )  # fmt: skip
        prior = TensorDictModule(
            prior_net, in_keys=[STATE, BELIEF, "action"],
            out_keys=[("next", "prior_logits"), ("next", STATE), ("next", BELIEF)],
        )  # fmt: skip
        posterior = TensorDictModule(
            posterior_net, in_keys=[("next", BELIEF), ("next", EMBED)],
            out_keys=[("next", "posterior_logits"), ("next", STATE)],
        )  # fmt: skip
        nxt = [("next", STATE), ("next", BELIEF)]
        vec_dec = DreamerV3MLP(feat, self.n_vec, depth=layers, num_cells=units)
        reward_net = DreamerV3MLP(feat, num_bins, depth=1, num_cells=units, outscale=0.0)
        cont_net = DreamerV3MLP(feat, 1, depth=1, num_cells=units)
        two_hot = SymExpTwoHot(num_bins)
        parts = [
            encoder,
            RSSMRolloutV3(prior, posterior, reset_key="is_init"),
            TensorDictModule(vec_dec, in_keys=nxt, out_keys=[("next", VEC_RECO)]),
        ]
        if self.decode_images:
            img_dec = DreamerV3ImageDecoder(feat, image_shape=(5, *size), depth=dec_depth)
            parts.append(TensorDictModule(img_dec, in_keys=nxt, out_keys=[("next", IMG_RECO)]))
        parts += [
            TensorDictModule(reward_net, in_keys=nxt, out_keys=[("next", "reward_logits")]),
            TensorDictModule(cont_net, in_keys=nxt, out_keys=[("next", CONT_LOGIT)]),
        ]
        world_model = TensorDictSequential(*parts)
        model_loss = DreamerV3ModelLoss(
            world_model, lambda_reco=reco_coef, lambda_reward=reward_coef,
            lambda_continue=cont_coef, continue_target_scale=1.0 - 1.0 / return_horizon,
            kl_mode="separate", lambda_dynamic=dyn_coef, lambda_representation=rep_coef,
            unimix=unimix, free_bits=free_nats, reco_symlog=[True, False][: 1 + self.decode_images],
            num_reward_bins=num_bins, detach_output=False,
        )  # fmt: skip
        model_loss.set_keys(
            pixels=[VEC, IMG][: 1 + self.decode_images],
            reco_pixels=[VEC_RECO, IMG_RECO][: 1 + self.decode_images],
            continue_pred=CONT_LOGIT,
        )

        # ---------------- imagination (latent states only; the same networks)
        latent = [STATE, BELIEF]
        reward_model = TensorDictSequential(
            TensorDictModule(reward_net, in_keys=latent, out_keys=["reward_logits"]),
            TensorDictModule(two_hot, in_keys=["reward_logits"], out_keys=["reward"]),
        )
        transition = TensorDictModule(
            prior_net, in_keys=[STATE, BELIEF, "action"],
            out_keys=["prior_logits", STATE, BELIEF],
        )  # fmt: skip
        env = DreamerEnv(WorldModelWrapper(transition, reward_model),
                         prior_shape=(stoch * classes,), belief_shape=(deter,))  # fmt: skip
        env.observation_spec = Composite(state=Unbounded(stoch * classes), belief=Unbounded(deter))
        env.state_spec = env.observation_spec.clone()
        env.action_spec = Bounded(-1.0, 1.0, (n,))
        env.reward_spec = Unbounded((1,))
        continuation = TensorDictSequential(
            TensorDictModule(cont_net, in_keys=latent, out_keys=[CONT_LOGIT]),
            TensorDictModule(_Sigmoid(), in_keys=[CONT_LOGIT], out_keys=[CONT_PROB]),
        )
        actor = ProbabilisticTensorDictSequential(
            TensorDictModule(BoundedNormalHead(feat, n, layers, units, min_std, max_std),
                             in_keys=latent, out_keys=["loc", "scale"]),
            ProbabilisticTensorDictModule(
                in_keys=["loc", "scale"], out_keys=["action"], distribution_class=IndependentNormal,
                default_interaction_type=InteractionType.RANDOM, return_log_prob=True,
            ),
        )  # fmt: skip
        value = TensorDictSequential(
            TensorDictModule(DreamerV3MLP(feat, num_bins, depth=layers, num_cells=units,
                                          outscale=0.0),
                             in_keys=latent, out_keys=["state_value_logits"]),
            TensorDictModule(two_hot, in_keys=["state_value_logits"], out_keys=["state_value"]),
        )  # fmt: skip
        actor_loss = DreamerV3ActorLoss(
            actor, value, env, continuation_model=continuation, imagination_horizon=imag_horizon,
            entropy_bonus=entropy_coef, use_reinforce=True,
        )  # fmt: skip
        # contdisc: the continuation model carries gamma = 1 - 1 / return_horizon already
        actor_loss.make_value_estimator(ValueEstimators.TDLambda, gamma=1.0, lmbda=lam)
        value_loss = DreamerV3ValueLoss(
            value, value_loss="two_hot", num_value_bins=num_bins, actor_loss=actor_loss,
            slow_critic_regularization=slowreg,
        )  # fmt: skip
        self.loss = DreamerV3Loss(
            model_loss, actor_loss, value_loss, replay_value_loss_weight=repval_coef,
            continuation_horizon=return_horizon, lmbda=lam,
        )  # fmt: skip
        self.target_update = SoftUpdate(value_loss, tau=slow_tau)

    # ------------------------------------------------------------------ components
    @property
    def n_dof(self) -> int:
        return int(self.qd_max.numel())

    @property
    def actor(self) -> ProbabilisticTensorDictSequential:
        return self.loss.actor_loss.actor_model

    @property
    def prior_net(self) -> RSSMPriorV3:
        return self.loss.model_loss.world_model[1].rssm_prior.module

    @property
    def posterior_net(self) -> RSSMPosteriorV3:
        return self.loss.model_loss.world_model[1].rssm_posterior.module

    @property
    def encoder(self) -> nn.Module:
        """Packed observation (..., D) -> embedding (..., units)."""
        return self.loss.model_loss.world_model[0].module

    def sample(self, batch: TensorDictBase) -> TensorDict:
        """A (B, H + 1) sequence batch (SequenceDataModule) -> the (B, H) RSSM sample.

        Step t: zero ``state`` / ``belief`` inputs (only step 0's are read, with
        ``is_init``), ``action`` a_t / qd_max in [-1, 1], and under ``"next"`` the packed
        o_{t+1}, its reconstruction targets, r_t, terminated_t (done = terminated: a Maze
        episode ends only at success or its time limit, the last row of its sequences).
        """
        hp = self.hparams
        h = hp.horizon
        if batch.batch_size[-1] != h + 1:
            raise ValueError(f"expected sequences of H + 1 = {h + 1} rows, got {batch.batch_size}")
        bs = batch.batch_size[:-1]
        x = self.layout.pack(batch)[..., 1:, :]  # (B, H, D)
        a = (batch.get(keys.ACTION)[..., :h, :] / self.qd_max).clamp(-1.0, 1.0)  # (B, H, n)
        term = batch.get(keys.TERMINATED)[..., :h, :]
        is_init = torch.zeros(*bs, h, 1, dtype=torch.bool, device=x.device)
        is_init[..., 0, :] = True
        nxt = {
            PACKED: x,
            VEC: x[..., : self.n_vec],
            "reward": batch.get(keys.REWARD)[..., :h, :],
            "terminated": term,
            "done": term.clone(),
        }
        if self.decode_images:
            o = self.layout.unpack(x)
            nxt[IMG] = torch.cat(
                [o[keys.RGB].movedim(-1, -3) / 255.0,
                 (o[keys.DEPTH] / self.depth_max).clamp(0, 1).unsqueeze(-3),
                 o[keys.PROXIMITY].clamp(0, 1).unsqueeze(-3)], dim=-3,
            )  # fmt: skip  (B, H, 5, h, w)
        sdim = hp.stoch * hp.classes
        return TensorDict(
            {
                STATE: x.new_zeros(*bs, h, sdim),
                BELIEF: x.new_zeros(*bs, h, hp.deter),
                "action": a,
                "is_init": is_init,
                "next": nxt,
            },
            batch_size=(*bs, h),
        )

    # ------------------------------------------------------------------ training
    def configure_optimizers(self):
        hp = self.hparams
        return DreamerV3Optimizer(
            self.loss.parameters(), lr=hp.lr, agc=hp.agc, warmup_steps=hp.warmup_steps
        )

    def losses(self, batch: TensorDictBase) -> tuple[Tensor, TensorDict]:
        """Total objective (sum of the ``loss_*`` terms) and DreamerV3Loss's output."""
        out = self.loss(self.sample(batch))
        total = sum(v.squeeze() for k, v in out.items() if k.startswith("loss_"))
        return total, out

    def _log(self, prefix: str, total: Tensor, out: TensorDict, bsz: int, **kw) -> None:
        names = ("loss_model_dynamic", "loss_model_representation", "loss_model_reco",
                 "loss_model_reward", "loss_model_continue", "loss_actor", "loss_value",
                 "loss_replay_value", "actor_entropy", "return_scale")  # fmt: skip
        logs = {f"{prefix}/loss": total.detach()}
        logs.update({f"{prefix}/{k.removeprefix('loss_')}": out.get(k).detach().squeeze()
                     for k in names if k in out.keys()})  # fmt: skip
        self.log_dict(logs, batch_size=bsz, **kw)

    def training_step(self, batch: TensorDictBase, batch_idx: int) -> Tensor:
        total, out = self.losses(batch)
        bsz = batch.batch_size[0]
        self._log("train", total, out, bsz, prog_bar=False)
        self.log("loss", total.detach(), prog_bar=True, batch_size=bsz, logger=False)
        return total

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        self.target_update.step()  # slow critic: Polyak average, rate slow_tau

    def validation_step(self, batch: TensorDictBase, batch_idx: int) -> None:
        total, out = self.losses(batch)
        self._log("val", total, out, batch.batch_size[0], prog_bar=True)

    def controller(self, seed: int = 0) -> DreamerV3Controller:
        """The closed-loop :class:`DreamerV3Controller` of this model."""
        return DreamerV3Controller(self, seed=seed)


class DreamerV3Controller(TensorDictModuleBase):
    """DreamerV3's actor on the filtered posterior state, as a
    :class:`~tactic.planners.interfaces.Controller`.

    Each step: the observation's entries (``model.layout``) are packed and embedded; torchrl's
    :class:`~torchrl.modules.RSSMStateEstimatorV3` advances the belief with the previous
    action and draws the posterior state (a zero state and action on the first step after
    :meth:`reset`); the actor's mode ``tanh(mean)`` gives ``keys.ACTION`` = ``a * qd_max``
    (n,) float32 rad/s, inside the joint speed limits. The posterior draw uses the
    controller's own generator state, seeded by ``seed`` at every :meth:`reset`.
    """

    needs_goal_observation = False
    out_keys = [keys.ACTION]

    def __init__(self, model: DreamerV3, seed: int = 0) -> None:
        super().__init__()
        self.model = model.eval()
        self.estimator = RSSMStateEstimatorV3(model.prior_net, model.posterior_net)
        self.in_keys = [k for k, _ in model.layout.entries]
        self.seed = seed
        self.reset()

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Start an episode: zero latent state, the generator re-seeded."""
        self._carry: TensorDict | None = None
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self._rng = torch.get_rng_state()

    @torch.inference_mode()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        m, hp = self.model, self.model.hparams
        x = m.layout.pack(td.select(*self.in_keys))  # (..., D)
        bs = x.shape[:-1]
        first = self._carry is None
        if first:
            self._carry = TensorDict(
                {STATE: x.new_zeros(*bs, hp.stoch * hp.classes),
                 BELIEF: x.new_zeros(*bs, hp.deter),
                 "previous_action": x.new_zeros(*bs, m.n_dof)}, batch_size=bs,
            )  # fmt: skip
        carry = self._carry
        carry.set(EMBED, m.encoder(x))
        carry.set("is_init", torch.full((*bs, 1), first, dtype=torch.bool))
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self._rng)
            self.estimator(carry)
            self._rng = torch.get_rng_state()
        loc, _ = m.actor[0].module(carry.get(STATE), carry.get(BELIEF))
        a = loc.clamp(-1.0, 1.0)  # (..., n) the actor's mode
        carry.set("previous_action", a)
        u = a * m.qd_max  # (..., n) rad/s, |u_i| <= qd_max_i
        if not torch.isfinite(u).all():
            raise FloatingPointError(f"dreamerv3: non-finite action {u}")
        td.set(keys.ACTION, u.to(torch.float32).to(td.device))
        return td


@CONTROLLERS.register(
    "dreamerv3", description="DreamerV3 (offline, torchrl): actor on the filtered RSSM state",
    uses_images=True, checkpoint_roles={"dreamerv3": ("dreamerv3",)},  # hashed into provenance
)  # fmt: skip
def build_dreamerv3(
    task: TaskSpec | None = None, dreamerv3: str | None = None, seed: int = 0
) -> DreamerV3Controller:
    """``dreamerv3``: the DreamerV3 checkpoint (explicit path, else the shipped one).

    The checkpoint must match the task's robot (joint count, speed limits) and skin.

    Raises:
        FileNotFoundError: no checkpoint (the message says where it was looked for and how
            to train one: ``tactic fit --config configs/maze/dreamerv3.yaml``).
        ValueError: the checkpoint was trained for another robot or skin.
    """
    model = load_for_task(DreamerV3, dreamerv3, "dreamerv3", task)
    return model.controller(seed=seed)


__all__ = ["BoundedNormalHead", "DreamerV3", "DreamerV3Controller", "IndependentNormal",
           "build_dreamerv3"]  # fmt: skip
