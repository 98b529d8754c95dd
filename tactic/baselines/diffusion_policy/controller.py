"""The ``diffusion-policy`` controller: receding-horizon execution of sampled action chunks.

Every control step the newest observation joins a history of the last T_o observations (at
the start of an episode the first observation fills it). When the queue of commands is empty
the policy samples a chunk of T_p commands by DDIM from that history and the goal, and its T_a
commands from the current step on are queued; each step pops one (40 Hz joint velocities,
scaled uniformly into the robot's limits). The sampler's random stream is re-seeded at every
:meth:`~DiffusionPolicyController.reset`, so an episode is reproducible.

The checkpoint is found by :func:`tactic.checkpoints.resolve_checkpoint` (role
``diffusion_policy``): ``diffusion_policy=`` a file (``tactic eval --diffusion-policy FILE``),
else the task's checkpoint subfolder (``checkpoints/maze/`` for ``maze`` and ``maze-dynamic``)
of ``$TACTIC_CHECKPOINTS`` or the shipped checkpoints; the shipped top-level
``diffusion_policy_maze.ckpt`` (trained on the redesigned Maze's ``data/maze_v1_40``) is found
for ``maze`` only after that subfolder, and refused for other tasks.

Examples:
    >>> from tactic.planners.controller import CONTROLLERS
    >>> CONTROLLERS["diffusion-policy"].uses_images
    True
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tactic import keys
from tactic.checkpoints import resolve_checkpoint
from tactic.planners.controller import CONTROLLERS

if TYPE_CHECKING:
    from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy
    from tactic.envs.task import TaskSpec
    from tactic.robots import Robot


class DiffusionPolicyController(TensorDictModuleBase):
    """A :class:`~tactic.planners.interfaces.Controller` running a trained
    :class:`~tactic.baselines.diffusion_policy.modeling.DiffusionPolicy`.

    Args:
        policy: the trained policy (eval mode).
        qd_max: (n,) joint speed limits, rad/s (commands are scaled uniformly into them).
        inference_steps: DDIM steps (default: the policy's).
        action_horizon: T_a, commands executed per chunk (default: the policy's).
        seed: seed of the sampler's noise, reset with every episode.
    """

    needs_goal_observation = False  # the goal pose is read from every observation
    out_keys = [keys.ACTION]

    def __init__(
        self,
        policy: DiffusionPolicy,
        qd_max: torch.Tensor,
        inference_steps: int | None = None,
        action_horizon: int | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.policy = policy.eval()
        hp = policy.hparams
        self.obs_horizon = int(hp.obs_horizon)
        self.action_horizon = int(action_horizon or hp.action_horizon)
        if not 1 <= self.action_horizon <= hp.pred_horizon - self.obs_horizon + 1:
            raise ValueError(f"action_horizon {self.action_horizon} outside [1, "
                             f"{hp.pred_horizon - self.obs_horizon + 1}]")  # fmt: skip
        self.inference_steps = int(inference_steps or hp.inference_steps)
        self.limit = torch.as_tensor(qd_max, dtype=torch.float32)
        self.in_keys = policy.in_keys
        self._obs_keys = [k for k in self.in_keys if k[0] == keys.OBS]
        self._goal_keys = [k for k in self.in_keys if k[0] == keys.GOAL]
        self.seed = seed
        self._history: deque = deque(maxlen=self.obs_horizon)
        self._queue: list[torch.Tensor] = []
        self._generator = torch.Generator(device=policy.device)
        self.reset()

    def reset(self, goal_observation: TensorDictBase | None = None) -> None:
        """Clear the observation history and the queued commands; re-seed the sampler."""
        self._history.clear()
        self._queue = []
        self._generator.manual_seed(self.seed)

    def _check(self, td: TensorDictBase) -> None:
        sizes = {keys.Q: self.policy.n_dof, keys.QD: self.policy.n_dof,
                 keys.TACTILE: self.policy.n_taxels}  # fmt: skip
        for key in self.in_keys:
            t = td.get(key, None)
            if t is None:
                raise KeyError(f"diffusion-policy needs observation entry {'/'.join(key)} "
                               "(images: build the env with images=True)")  # fmt: skip
            n = sizes.get(key)
            if n is not None and tuple(t.shape) != (n,):
                raise ValueError(f"observation {'/'.join(key)} has shape {tuple(t.shape)}; the "
                                 f"policy was trained with shape ({n},)")  # fmt: skip
            if t.is_floating_point() and not bool(torch.isfinite(t).all()):
                raise ValueError(f"controller input {'/'.join(key)} contains NaN or inf")

    def _batch(self, td: TensorDictBase) -> TensorDict:
        """The (1,) policy batch: (1, T_o, ...) history and the (1, ...) goal."""
        hist = list(self._history)
        hist = [hist[0]] * (self.obs_horizon - len(hist)) + hist
        obs = torch.stack(hist)  # (T_o,)
        out = TensorDict({k: obs.get(k)[None] for k in self._obs_keys}, batch_size=[1])
        for k in self._goal_keys:
            out.set(k, td.get(k)[None].to(torch.float32))
        return out.to(self.policy.device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._check(tensordict)
        self._history.append(tensordict.select(*self._obs_keys).clone())
        if not self._queue:
            chunk = self.policy.sample(self._batch(tensordict), steps=self.inference_steps,
                                       generator=self._generator)[0]  # (T_p, n)
            start = self.obs_horizon - 1
            run = chunk[start : start + self.action_horizon].cpu()
            # uniformly into the limits, direction kept (as the sanity controllers do)
            s = (self.limit / run.abs().clamp_min(1e-12)).amin(-1, keepdim=True).clamp(max=1.0)
            self._queue = list((run * s).unbind(0))
        action = self._queue.pop(0).to(torch.float32)
        if not bool(torch.isfinite(action).all()):
            raise FloatingPointError(f"diffusion-policy: non-finite action {action}")
        tensordict.set(keys.ACTION, action.to(tensordict.device))
        return tensordict


@CONTROLLERS.register(
    "diffusion-policy",
    description="Diffusion Policy baseline (Chi et al.): DDIM-sampled action chunks, BC on experts",
    uses_images=True,
    checkpoint_roles={"diffusion_policy": ("diffusion_policy",)},  # hashed into provenance
)
def build_diffusion_policy(
    task: TaskSpec | None = None,
    robot: Robot | None = None,
    diffusion_policy: str | Path | None = None,
    inference_steps: int | None = None,
    action_horizon: int | None = None,
    seed: int = 0,
    device: str | torch.device = "cpu",
) -> DiffusionPolicyController:
    """``diffusion-policy`` on the task's robot, from the checkpoint ``diffusion_policy``
    (default: the shipped one).

    Raises:
        FileNotFoundError: no checkpoint given and none shipped (the message says where it
            looked and how to train one).
        ValueError: the checkpoint was trained for another joint or taxel count.
    """
    from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy
    from tactic.baselines.sanity import _robot  # imported here: sanity imports the registry

    group = task.checkpoints if task is not None else None  # the task's model subfolder
    path = resolve_checkpoint(diffusion_policy, "diffusion_policy", group=group)
    policy = DiffusionPolicy.load(path, map_location=device)
    robot = _robot(task, robot)
    if (policy.n_dof, policy.n_taxels) != (robot.n_dof, robot.n_taxels):
        raise ValueError(
            f"diffusion-policy checkpoint {path} was trained with {policy.n_dof} joints and "
            f"{policy.n_taxels} taxels; robot {robot.name!r} (skin {robot.layout.name!r}) has "
            f"{robot.n_dof} and {robot.n_taxels}: train one on this task's data "
            "(tactic fit --config configs/maze/diffusion_policy.yaml)"
        )
    return DiffusionPolicyController(policy, robot.qd_max, inference_steps, action_horizon, seed)
