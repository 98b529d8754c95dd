"""What a collection records: :class:`CollectConfig` and the registered size presets.

A preset is a registered :class:`CollectConfig` with some fields set; ``preset(name,
**overrides)`` builds it with further field overrides (an unknown preset or field is an
error). A new preset is one registration::

    PRESETS.register("tiny", functools.partial(CollectConfig, n_expert=1, n_random=1))

Examples:
    >>> cfg = preset("ci", n_random=1)
    >>> cfg.n_expert, cfg.n_random, cfg.image_size
    (2, 1, 32)
    >>> PRESETS.names()
    ['ci', 'paper', 'small']
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import asdict, dataclass, field

import numpy as np

from tactic.data.drivers import RandomPlayConfig, TrackConfig
from tactic.data.rrt import RRTConfig
from tactic.data.schema import KINDS
from tactic.registry import Registry


@dataclass
class CollectConfig:
    """What to collect. The defaults are the paper's Maze dataset (App. "Offline dataset")."""

    task: str = "maze"
    n_expert: int = 125  # expert episodes (successful only)
    n_random: int = 125  # random-play episodes
    expert_seconds: float = 30.0  # s, time limit of an expert episode (ends at success)
    random_seconds: float = 30.0  # s, length of a random-play episode (ends early at success)
    image_size: int = 64  # px, square RGB-D / segmentation / proximity images
    images: bool = True  # record the image modalities
    expert: str = "track"  # expert driver (tactic.data.drivers.DRIVERS): "track" or "tactic-k"
    seed: int = 0  # base seed of every episode's layout and driver streams
    max_attempts: int = 20  # attempts per episode slot before giving up on it
    replay_tol: float = 1e-6  # rad, largest joint difference tolerated between sim and replay
    planner: RRTConfig = field(default_factory=RRTConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    random_play: RandomPlayConfig = field(default_factory=RandomPlayConfig)

    def count(self, kind: str) -> int:
        return {"expert": self.n_expert, "random": self.n_random}[kind]

    def seconds(self, kind: str) -> float:
        return {"expert": self.expert_seconds, "random": self.random_seconds}[kind]

    def fingerprint(self) -> dict:
        """Everything that must not change when a dataset is extended or resumed."""
        d = asdict(self)
        for k in ("n_expert", "n_random"):
            d.pop(k)
        return d


PRESETS: Registry[CollectConfig] = Registry("preset")
PRESETS.register(
    "ci",
    functools.partial(
        CollectConfig, n_expert=2, n_random=2, expert_seconds=10.0, random_seconds=2.0,
        image_size=32,
    ),
    description="a few short episodes, for tests and CI (about a minute on one core)",
)  # fmt: skip
PRESETS.register(
    "small",
    functools.partial(
        CollectConfig, n_expert=20, n_random=20, expert_seconds=15.0, random_seconds=15.0
    ),
    description="collectable on a laptop CPU in well under an hour (about 15k frames at 64 x 64)",
)
PRESETS.register(
    "paper",
    functools.partial(
        CollectConfig, n_expert=125, n_random=125, expert_seconds=30.0, random_seconds=30.0
    ),
    description="the paper's volume: 125 + 125 episodes of about 30 s",
)


def preset(name: str, **overrides) -> CollectConfig:
    """A registered :class:`CollectConfig` preset (``ci``, ``small``, ``paper``) with overrides.

    Raises:
        KeyError: for an unknown preset name, listing the known ones.
        TypeError: for an unknown field, listing the accepted ones.
    """
    return PRESETS.make(name, **overrides)


def config_from_dict(d: dict) -> CollectConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`CollectConfig` (e.g. from metadata)."""
    d = dict(d)
    sub = {"planner": RRTConfig, "track": TrackConfig, "random_play": RandomPlayConfig}
    for k, cls in sub.items():
        if k in d:
            vals = {f.name: d[k][f.name] for f in dataclasses.fields(cls) if f.name in d[k]}
            vals = {n: tuple(v) if isinstance(v, list) else v for n, v in vals.items()}
            d[k] = cls(**vals)
    return CollectConfig(**d)


def episode_seed(seed: int, kind: str, index: int, attempt: int) -> int:
    """The layout seed (uint32) of one attempt of one episode slot.

    Derived by hashing, so datasets never reuse the small consecutive seeds of
    ``tactic eval`` (0, 1, 2, ...) and slots stay independent of the collection order.
    """
    ss = np.random.SeedSequence([seed, KINDS.index(kind), index, attempt])
    return int(ss.generate_state(1)[0])
