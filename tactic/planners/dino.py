"""Planning with the DINO-WM-style world model (Granular): controllers ``dino-*``.

:class:`~tactic.models.dino_wm.DinoWM` is a :class:`~tactic.models.vjepa_ac.VJEPA2AC` with
another encoder, conditioning and a particle readout, so the V-JEPA planners' machinery runs it
unchanged (:mod:`tactic.planners.vjepa`): :class:`~tactic.planners.vjepa.VJEPARollout` is the
latent rollout model (frames ``frame_stride`` control periods apart; the goal latent is the
encoding of the task's goal observation, for Granular the scene with the particles on the
target pile and the arm at the goal configuration), and the cost is
:class:`~tactic.planners.hybrid_goal.HybridGoalCost`:

    J(u) = w_latent * mean|z_hat_{t+H} - z_g|  +  w_ee * ||p_ee(q_hat_{t+H}) - p_goal||_2

For Granular ``p_goal`` (``keys.GOAL_POS``) is the hand's goal position, pointing down with the
paddle 8 cm over the target pile's centre (docs/tasks.md): the kinematic term pulls the end
effector's FK path toward the pile's region, where the pushes end. DINO-WM's own planner is
CEM on the latent term alone.

=====================  ===================================================================
dino-cem               DINO-WM's planner: CEM on the L1 latent goal energy
dino-cem-hybrid        the same + the FK end-effector goal term (w_ee ||p_ee - p_goal||)
dino-mppi              MPPI (no contact shaping, no QP) on the latent goal energy
dino-mppi-hybrid       MPPI on the hybrid goal cost
=====================  ===================================================================

Options are the ``vjepa-*`` controllers' (``task``, ``world_model``, ``goal``, ``cem`` or
``mppi``, ``robot``, ``device``); the default checkpoint is the role ``dino_wm`` in the task's
checkpoint folder, ``checkpoints/<task.checkpoints>/dino_wm_cpu.ckpt`` (not shipped: train it
with ``tactic fit --config configs/granular/dino_wm_cpu.yaml``).
"""

from __future__ import annotations

import inspect

from tactic.planners.controller import CONTROLLERS, PlannerModule, _variant
from tactic.planners.vjepa import _build as _vjepa_build

ROLE = "dino_wm"


def _build(**options) -> PlannerModule:
    """A DINO-WM planner from a ``dino_wm`` checkpoint (:func:`tactic.planners.vjepa._build`)."""
    from tactic.models.dino_wm import DinoWM

    return _vjepa_build(model_cls=DinoWM, role=ROLE, **options)


_build.__signature__ = inspect.signature(_vjepa_build)  # type: ignore[attr-defined]


def _register(name: str, description: str, planner: str, hybrid: bool) -> None:
    drop = ["mppi" if planner == "cem" else "cem", "model_cls", "role"]
    build = _variant(_build, drop, planner=planner, hybrid=hybrid)
    CONTROLLERS.register(name, build, description=description, uses_images=True,
                         checkpoint_roles={"world_model": (ROLE,)})  # fmt: skip


_register("dino-cem", "DINO-WM planner: CEM on the L1 latent goal energy", "cem", False)
_register("dino-cem-hybrid", "DINO-WM CEM + the FK end-effector goal term", "cem", True)
_register("dino-mppi", "MPPI on the DINO-WM latent goal energy", "mppi", False)
_register("dino-mppi-hybrid", "MPPI on the DINO-WM hybrid goal cost", "mppi", True)
