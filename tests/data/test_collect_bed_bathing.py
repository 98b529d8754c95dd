"""``tactic collect`` on Bed Bathing: the ci preset end to end (slow: a few minutes)."""

import numpy as np
import pytest

from tactic import keys
from tactic.data.collect import collect
from tactic.data.presets import preset
from tactic.data.storage import EpisodeStore


@pytest.mark.slow
def test_the_ci_preset_collects_bed_bathing(tmp_path):
    report = collect(tmp_path / "bb", preset("ci", task="bed-bathing"), progress=False)
    assert report["failed"] == [] and report["collected"] == 4
    store = EpisodeStore(tmp_path / "bb")
    kinds = sorted(e["kind"] for e in store.entries)
    assert kinds == ["expert", "expert", "random", "random"]
    for i, e in enumerate(store.entries):
        td = store[i]
        assert td.get(keys.TACTILE).shape[-1] == 168
        if e["kind"] == "expert":
            assert e["success"]  # coverage reached within the expert's time
            # the goal entries follow the subgoals: the approach, then the wipe points
            goals = np.unique(td.get(keys.GOAL_POS).numpy().round(5), axis=0)
            assert len(goals) >= 2
