"""FV on all links, jerk after the first second and where the contact force went."""

import numpy as np
import pytest

from tactic.eval.metrics import link_force_violations, mean_jerk, pooled_force_shares, summarize
from tactic.eval.runner import episode_record, run_episode
from tactic.planners.controller import make_controller


def test_link_force_violations_count_steps_with_any_link_above_f_safe():
    f = np.zeros((4, 3, 2))
    f[1, 0] = [10.0, 6.0]  # 16 N on link 0, only 10 N of it sensed
    f[2, 2] = [0.0, 14.0]  # 14 N: below
    f[3, 1] = [0.0, 40.0]  # unsensed, above
    assert link_force_violations(f, 15.0) == 2
    assert link_force_violations(np.zeros((0, 3, 2)), 15.0) == 0


def test_pooled_shares_weigh_episodes_by_impulse():
    eps = [
        {"link_force_Ns": {"hand": [0.0, 3.0], "forearm": [1.0, 0.0]}},
        {"link_force_Ns": {"forearm": [4.0, 0.0]}},
        {"link_force_Ns": {}},
    ]
    s = pooled_force_shares(eps)
    assert s["sensed_share"] == pytest.approx(5 / 8)
    assert s["link_shares"]["hand"] == {"share": 3 / 8, "sensed_fraction": 0.0}
    assert list(s["link_shares"]) == ["forearm", "hand"]  # largest share first
    assert pooled_force_shares([{}])["sensed_share"] is None


def test_an_episode_record_carries_both_fv_counts_and_the_force_shares():
    from tactic.envs import make

    env = make("maze", seed=2, images=False, max_steps=60, skin_layout="kinova-22")
    ctrl = make_controller("joint-p", task=env.task)
    tr = run_episode(env, ctrl, seed=2)
    rec = episode_record(tr, env.task.control_dt, env.task.f_safe)
    a = tr.arrays()
    assert a["link_force"].shape == (tr.steps, len(tr.link_names), 2)
    assert rec["fv_all"] >= rec["fv"] >= 0  # a sensed violation is also a link violation
    assert rec["jerk_after_1s"] == pytest.approx(mean_jerk(a["actions"][40:], 0.025))
    total = a["link_force"].sum() * 0.025
    assert rec["contact_force_Ns"] == pytest.approx(total, rel=1e-5)
    if total > 0:
        sensed = sum(s for s, _ in rec["link_force_Ns"].values())
        assert rec["sensed_share"] == pytest.approx(sensed / total, rel=1e-5)
    row = summarize([rec])
    assert {"fv_all_mean", "jerk_after_1s_mean", "sensed_share", "link_shares"} <= set(row)
    env.close()
