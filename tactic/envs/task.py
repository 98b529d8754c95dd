"""What a task tells the controllers and the metrics: one small, typed record.

Every environment exposes ``env.task`` (a :class:`TaskSpec`). Controllers are built from it
(``make_controller(name, task=env.task)``) so that the planner's force costs, the contact
shaping, the safety QP and the metrics all use the task's F_safe, f_min and control period:
``make("maze", f_safe=10)`` reaches the planner instead of leaving it at a global default.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TaskSpec:
    """Limits and rates shared by a task, its controllers and its metrics.

    Attributes:
        name: registered task name.
        robot: registered robot name.
        n_dof: arm joints (the action size).
        n_taxels: taxels of the robot's skin layout.
        control_dt: s, Delta t between commands (1 / control rate).
        f_safe: N, F_safe, per-taxel safe force (force costs, QP, FV metric).
        f_min: N, f_min, active-contact threshold (shaping, spring cost).
        max_steps: episode cap in control steps.
        goal_keys: the goal entries a controller reads (the goal need not be an EE pose).
        skin: the robot's taxel layout, so a controller loads the same skin as the task.
        checkpoints: the subfolder of a checkpoint directory with the learned models of this
            task (:func:`tactic.checkpoints.resolve_checkpoint`); None: the top level.
        planner: planner settings tuned for this task on seeds that are not evaluation
            seeds, then frozen (:mod:`tactic.planners.overrides`): every controller built for
            the task starts from them; an explicit configuration or ``--set`` goes on top.
    """

    name: str
    robot: str
    n_dof: int
    n_taxels: int
    control_dt: float = 0.025  # Delta t, s (40 Hz)
    f_safe: float = 15.0  # F_safe, N
    f_min: float = 2.0  # f_min, N
    max_steps: int = 1200
    goal_keys: tuple = field(default_factory=tuple)
    skin: str | None = None  # taxel layout name (tactic.robots.SKIN_LAYOUTS); None: default
    checkpoints: str | None = None  # checkpoint subfolder of the task's learned models
    # the task's tuned planner settings, ((section.field, value), ...) as --set takes them
    planner: tuple = ()

    @property
    def control_hz(self) -> float:
        return 1.0 / self.control_dt

    @property
    def episode_s(self) -> float:
        """Episode cap in seconds."""
        return self.max_steps * self.control_dt
