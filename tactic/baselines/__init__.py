"""Controllers the method is compared against.

- :mod:`tactic.baselines.sanity`: ``joint-p`` (an oracle joint-space P-controller handed the
  goal configuration) and ``straight-ee`` (a task-space straight line with damped least
  squares). Neither plans nor handles contact: a task on which they succeed does not need the
  method, so every task is checked against them before it is used for a claim.
- :mod:`tactic.baselines.diffusion_policy`: ``diffusion-policy``, Diffusion Policy (Chi et
  al.) trained by behaviour cloning on the expert episodes (docs/baselines.md).

Each is a :class:`tactic.planners.interfaces.Controller` (``reset(goal_observation)``,
``__call__(td) -> td`` writing ``"action"``), registered in the controller registry.
"""

from tactic.baselines.sanity import JointP, JointPConfig, StraightEE, StraightEEConfig

__all__ = ["JointP", "JointPConfig", "StraightEE", "StraightEEConfig"]
