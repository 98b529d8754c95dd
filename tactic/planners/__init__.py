"""Planners: STORM-style smooth sampling, contact-aware shaping and the safety projection,
the MPPI planner, its rollout models and costs, CEM and the hybrid goal cost of pretrained
world models, and the declared interfaces.

Controllers by name: :func:`tactic.planners.controller.make_controller`.
"""

from tactic.planners.cem import CEM, CEMConfig
from tactic.planners.costs import KinematicCost, KinematicCostConfig
from tactic.planners.hybrid_goal import HybridGoalConfig, HybridGoalCost, with_kinematics
from tactic.planners.interfaces import Controller, LatentRolloutModel, Planner, RolloutModel
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout
from tactic.planners.sampling import HaltonSplineNoise, NoiseConfig, with_mean_particle
from tactic.planners.shaping import (
    ShapedPerturbations,
    ShapingConfig,
    contact_projectors,
    safety_projection,
    shape_perturbations,
    shaping_matrix,
)

__all__ = [
    "CEM",
    "MPPI",
    "CEMConfig",
    "Controller",
    "HaltonSplineNoise",
    "HybridGoalConfig",
    "HybridGoalCost",
    "KinematicCost",
    "KinematicCostConfig",
    "KinematicRollout",
    "LatentRolloutModel",
    "MPPIConfig",
    "NoiseConfig",
    "Planner",
    "RolloutModel",
    "ShapedPerturbations",
    "ShapingConfig",
    "contact_projectors",
    "safety_projection",
    "shape_perturbations",
    "shaping_matrix",
    "with_kinematics",
    "with_mean_particle",
]
