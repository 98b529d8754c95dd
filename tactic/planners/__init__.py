"""Planners: STORM-style smooth sampling, contact-aware shaping and the safety projection,
the MPPI planner, its rollout models and costs, and the declared interfaces.

Controllers by name: :func:`tactic.planners.controller.make_controller`.
"""

from tactic.planners.costs import KinematicCost, KinematicCostConfig
from tactic.planners.interfaces import Controller, LatentRolloutModel, RolloutModel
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
    "MPPI",
    "Controller",
    "HaltonSplineNoise",
    "KinematicCost",
    "KinematicCostConfig",
    "KinematicRollout",
    "LatentRolloutModel",
    "MPPIConfig",
    "NoiseConfig",
    "RolloutModel",
    "ShapedPerturbations",
    "ShapingConfig",
    "contact_projectors",
    "safety_projection",
    "shape_perturbations",
    "shaping_matrix",
    "with_mean_particle",
]
