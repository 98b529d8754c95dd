"""Learned models: the contact-centric world model (C1 + C3) and its draft predictor.

``WorldModel`` and ``DraftWorldModel`` are LightningModules trained with ``tactic fit``
(configs in ``configs/maze/``); building blocks live in ``encoders``, ``predictor``, ``heads``
and ``losses``; ``testing`` has synthetic data; ``bench`` the speed measurements.
"""

from tactic.models.draft import DraftWorldModel
from tactic.models.world_model import WorldModel

__all__ = ["WorldModel", "DraftWorldModel"]
