"""Planners: STORM-style smooth sampling, contact-aware shaping and the safety projection."""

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
    "HaltonSplineNoise",
    "NoiseConfig",
    "ShapedPerturbations",
    "ShapingConfig",
    "contact_projectors",
    "safety_projection",
    "shape_perturbations",
    "shaping_matrix",
    "with_mean_particle",
]
