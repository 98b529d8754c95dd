"""Robot descriptions, taxel layouts and batched kinematics.

Adding a robot is a new builder + one registration: a function returning a
:class:`Robot` (its MJCF, end-effector link, speed limits, skin layout JSON and the
simulation constants: armature, gravity compensation, impedance gains, home configuration),
decorated with ``@ROBOTS.register("name")``; ``load_robot("name")`` then builds it and every
environment, model and planner sizes itself from ``robot.n_dof`` and ``robot.n_taxels``.
"""

from tactic.robots.robot import (
    DEFAULT_ROBOT,
    ROBOTS,
    SKIN_LAYOUTS,
    Robot,
    TaxelLayout,
    load_layout,
    load_robot,
)

__all__ = [
    "DEFAULT_ROBOT",
    "ROBOTS",
    "SKIN_LAYOUTS",
    "Robot",
    "TaxelLayout",
    "load_layout",
    "load_robot",
]
