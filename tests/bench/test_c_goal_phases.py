"""scripts/c_goal_phases.py: per-state rows and their phase summary on states whose answers
are known by construction (the script's closed loop itself is the gates' record_states)."""

from types import SimpleNamespace

import pytest
import torch

from tactic.testing.scripts import load_script


def _script():
    return load_script("c_goal_phases")


def _state(step, goal_sign, n=40):
    ee = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
    goal = goal_sign * 5.0 * ee  # c_goal agrees (+) or disagrees (-) with the kinematic term
    total = ee + goal
    scores = {"full/ee_pos": ee, "full/goal": goal, "full/total": total}
    return SimpleNamespace(seed=7, step=step, scores=scores)


def test_rows_and_phases_follow_the_constructed_rankings():
    mod = _script()
    states = [_state(0, +1.0), _state(20, -1.0), _state(40, -1.0)]
    idx = torch.arange(0, 40, 4)
    # the true outcome: the goal distance after H grows with the kinematic cost
    outcomes = [{"idx": idx, "goal_dist": s.scores["full/ee_pos"][idx].numpy()} for s in states]
    mppi = SimpleNamespace(cfg=SimpleNamespace(temperature=0.05, normalize_costs=False))
    dist = {0: 0.5, 20: 0.1, 40: 0.05}  # far, then near the goal
    rows = mod.state_rows(SimpleNamespace(states=states), outcomes, mppi, lambda s: dist[s.step])
    assert [r["ee_goal_m"] for r in rows] == [0.5, 0.1, 0.05]
    assert [r["rho_goal_ee"] for r in rows] == pytest.approx([1.0, -1.0, -1.0])
    assert [r["rho_goal_true"] for r in rows] == pytest.approx([1.0, -1.0, -1.0])
    assert all(r["rho_ee_true"] == pytest.approx(1.0) for r in rows)
    assert [r["rho_total_true"] for r in rows] == pytest.approx([1.0, -1.0, -1.0])  # 6x / -4x ee
    assert all(r["rho_value_true"] != r["rho_value_true"] for r in rows)  # no value: NaN
    assert all(r["decides"] == "goal" for r in rows)  # c_goal is 5x the kinematic term
    ph = mod.summarise(rows, near=0.15)
    assert ph["near"]["states"] == 2 and ph["far"]["states"] == 1 and ph["all"]["states"] == 3
    assert ph["near"]["rho_goal_true"]["mean"] == pytest.approx(-1.0)
    assert ph["far"]["rho_goal_true"]["mean"] == pytest.approx(1.0)
    assert ph["all"]["decides"] == {"goal": 1.0}
