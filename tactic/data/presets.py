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
from tactic.data.push import PushConfig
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
    random: str = "random"  # random-play driver (DRIVERS; Granular: "random-push")
    seed: int = 0  # base seed of every episode's layout and driver streams
    max_attempts: int = 20  # attempts per episode slot before giving up on it
    replay_tol: float = 1e-6  # rad, largest joint difference tolerated between sim and replay
    planner: RRTConfig = field(default_factory=RRTConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    random_play: RandomPlayConfig = field(default_factory=RandomPlayConfig)
    push: PushConfig = field(default_factory=PushConfig)  # the Granular pushing drivers

    def count(self, kind: str) -> int:
        return {"expert": self.n_expert, "random": self.n_random}[kind]

    def seconds(self, kind: str) -> float:
        return {"expert": self.expert_seconds, "random": self.random_seconds}[kind]

    def fingerprint(self) -> dict:
        """Everything that must not change when a dataset is extended or resumed.

        Driver fields added later (:data:`_ADDED_DEFAULTS`) enter only when they differ from
        their defaults, so datasets collected before they existed keep their fingerprint.
        """
        d = asdict(self)
        for k in ("n_expert", "n_random"):
            d.pop(k)
        for k, default in _ADDED_FIELDS.items():
            if d[k] == default:
                d.pop(k)
        for sub, added in _ADDED_DEFAULTS.items():
            for k, default in added.items():
                if d[sub][k] == default:
                    d[sub].pop(k)
        return d


# driver options added after datasets were first collected: their defaults reproduce the
# earlier behaviour exactly, and are left out of the fingerprint
_ADDED_DEFAULTS = {
    "track": {"cruise": False, "qd_fraction": 1.0},
    "random_play": {"qd_fraction": 1.0},
}


# fields added after datasets were first collected: left out of the fingerprint at their
# defaults, so datasets collected before they existed keep their fingerprint
_ADDED_FIELDS = {"random": "random", "push": asdict(PushConfig())}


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

# Driver speeds of the ``paper`` preset, chosen so the dataset's per-joint action distribution
# covers TACTIC-K's candidate batches on the Maze (``tactic data coverage``; measured in
# issue 14: the planner's candidates have a per-joint std of 0.35-0.75 rad/s and reach the
# limits qd_max = 1.22-1.39 rad/s, while the ``small`` speeds give a std of 0.09-0.22 rad/s
# and leave 48 % of the candidate entries outside the dataset's mean +- 3 std).
PAPER_TRACK = TrackConfig(speed=(0.35, 1.4), cruise=True)  # up to ~qd_max, L2 norm
PAPER_RANDOM_PLAY = RandomPlayConfig(
    drift_speed=(0.1, 0.5),  # rad/s along the path
    noise_std=(0.3, 1.0),  # rad/s per joint: up to the limits, clipped there
    pull_max=1.2,  # rad/s
)


def paper_preset(**overrides) -> CollectConfig:
    """The paper's Maze dataset: 125 expert + 125 random-play episodes of up to 30 s at
    40 Hz on task ``maze``, with driver speeds up to the joint-velocity limits.

    Collect it in the background (parallel workers; rerun the same command to resume)::

        tactic collect --task maze --preset paper --workers 8 --out data/maze

    Check its coverage against the planner with
    ``tactic data coverage data/maze --states 200 --plot runs/maze_coverage.png``.
    """
    base = dict(
        n_expert=125,
        n_random=125,
        expert_seconds=30.0,
        random_seconds=30.0,
        track=dataclasses.replace(PAPER_TRACK),
        random_play=dataclasses.replace(PAPER_RANDOM_PLAY),
    )
    return CollectConfig(**{**base, **overrides})


PRESETS.register(
    "paper",
    paper_preset,
    description="the paper's volume and coverage: 125 + 125 episodes of about 30 s, driver "
    "speeds up to the joint-velocity limits",
)


# Presets of a task whose data differ from the Maze's in drivers and sizes: task -> the
# registry of its presets, with the same names as PRESETS; preset() looks here first.
TASK_PRESETS: dict[str, Registry[CollectConfig]] = {}


def _granular(**fixed) -> functools.partial:
    return functools.partial(CollectConfig, task="granular", expert="push",
                             random="random-push", **fixed)  # fmt: skip


# Granular (tactic.envs.granular): scripted pushes toward the pile and random pushes, no
# joint-space path; "paper" is DINO-WM-sized: 1000 episodes (200 scripted + 800 random
# pushing), the trajectory count of DINO-WM's granular dataset, of 30 s at 40 Hz each.
TASK_PRESETS["granular"] = Registry("granular preset")
TASK_PRESETS["granular"].register(
    "ci", _granular(n_expert=1, n_random=1, expert_seconds=2.0, random_seconds=2.0,
                    image_size=32),
    description="one short scripted and one random-push episode, for tests",
)  # fmt: skip
TASK_PRESETS["granular"].register(
    "small",
    _granular(n_expert=20, n_random=40, expert_seconds=15.0, random_seconds=15.0),
    description="60 episodes of 15 s (36k frames at 64 x 64)",
)
TASK_PRESETS["granular"].register(
    "paper",
    _granular(n_expert=200, n_random=800, expert_seconds=30.0, random_seconds=30.0),
    description="DINO-WM-sized: 1000 episodes of 30 s (200 scripted + 800 random pushing)",
)


def preset(name: str, **overrides) -> CollectConfig:
    """A registered :class:`CollectConfig` preset (``ci``, ``small``, ``paper``) with overrides.

    With ``task=`` a task that has presets of its own (:data:`TASK_PRESETS`: ``granular``),
    the task's preset of that name is used.

    Raises:
        KeyError: for an unknown preset name, listing the known ones.
        TypeError: for an unknown field, listing the accepted ones.
    """
    own = TASK_PRESETS.get(overrides.get("task"))
    if own is not None:
        return own.make(name, **{k: v for k, v in overrides.items() if k != "task"})
    return PRESETS.make(name, **overrides)


def config_from_dict(d: dict) -> CollectConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`CollectConfig` (e.g. from metadata)."""
    d = dict(d)
    sub = {"planner": RRTConfig, "track": TrackConfig, "random_play": RandomPlayConfig,
           "push": PushConfig}  # fmt: skip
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
