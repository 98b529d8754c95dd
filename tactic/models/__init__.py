"""Learned models: the contact-centric world model (C1 + C3) and its draft predictor.

``WorldModel`` and ``DraftWorldModel`` are LightningModules trained with ``tactic fit``
(configs in ``configs/maze/``); building blocks live in ``encoders`` (with the registry of
vision backbones, ``BACKBONES``), ``predictor``, ``heads`` and ``losses``; ``value`` holds the
goal-conditioned IQL terminal value. Synthetic data and tiny models for tests are in
:mod:`tactic.testing.models`; the speed measurements in :mod:`tactic.bench`.
"""

from tactic.models.draft import DraftWorldModel
from tactic.models.encoders import BACKBONES
from tactic.models.world_model import WorldModel

__all__ = ["BACKBONES", "WorldModel", "DraftWorldModel"]
