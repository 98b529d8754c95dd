"""``tactic data coverage``: dataset statistics against NumPy, the planner's candidate batches."""

import json

import numpy as np
import pytest

from tactic import keys
from tactic.data.coverage import (
    action_stats,
    contact_regimes,
    coverage_report,
    dataset_actions,
    dataset_max_force,
    outside_fractions,
    planner_candidates,
)
from tactic.data.storage import EpisodeStore
from tactic.testing.data import make_synthetic_dataset

ROWS = (20, 15, 30, 12)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = make_synthetic_dataset(tmp_path_factory.mktemp("cov") / "ds", ROWS, image_size=None)
    return EpisodeStore(root)


def test_dataset_actions_drop_each_padding_row(store):
    a = dataset_actions(store)
    ref = np.concatenate([td.get(keys.ACTION).numpy()[:-1] for td in store.episodes])
    assert a.shape == (sum(ROWS) - len(ROWS), 7)
    np.testing.assert_array_equal(a, ref)
    f = dataset_max_force(store)
    ref_f = np.concatenate([td.get(keys.TACTILE).numpy().max(1) for td in store.episodes])
    np.testing.assert_array_equal(f, ref_f)


def test_action_stats_match_numpy(store):
    a = dataset_actions(store)
    s = action_stats(a)
    assert s["count"] == len(a)
    np.testing.assert_allclose(s["mean"], a.mean(0), rtol=1e-12)
    np.testing.assert_allclose(s["std"], np.sqrt(((a - a.mean(0)) ** 2).mean(0)), rtol=1e-10)
    for p in (1, 5, 50, 95, 99):
        np.testing.assert_allclose(s[f"p{p}"], np.percentile(a, p, axis=0), rtol=1e-12)
    # leading dimensions are flattened: (S, N, H, n) candidates
    s4 = action_stats(a[:56].reshape(2, 4, 7, 7))
    np.testing.assert_allclose(s4["mean"], a[:56].mean(0), rtol=1e-12)


def test_outside_fractions_against_an_explicit_loop(store):
    a = dataset_actions(store)
    rng = np.random.default_rng(1)
    cand = rng.normal(0.0, 2.5, (3, 10, 8, 7))  # wider than the (unit) dataset
    out = outside_fractions(a, cand)
    flat = cand.reshape(-1, 7)
    for j in range(7):
        m, s = a[:, j].mean(), a[:, j].std()
        lo, hi = np.percentile(a[:, j], [0.5, 99.5])
        sig = np.mean([(x < m - 3 * s) or (x > m + 3 * s) for x in flat[:, j]])
        rng_ = np.mean([(x < lo) or (x > hi) for x in flat[:, j]])
        assert out["sigma"]["per_joint"][j] == pytest.approx(sig)
        assert out["range"]["per_joint"][j] == pytest.approx(rng_)
    assert out["sigma"]["all"] == pytest.approx(np.mean(out["sigma"]["per_joint"]))
    assert 0.1 < out["sigma"]["all"] < 0.5  # a 2.5x wider normal: ~23 % beyond 3 std
    # the dataset against itself: with M < 200 distinct values per joint, the interpolated
    # 0.5 / 99.5 % percentiles lie strictly inside [min, max], so just the two extremes fall out
    self_out = outside_fractions(a, a)
    assert self_out["range"]["all"] == pytest.approx(2 / len(a))


def test_contact_regimes_fractions_and_percentiles():
    f = np.array([0.0, 0.0, 1.0, 2.0, 2.5, 10.0, 15.0, 20.0])
    r = contact_regimes(f, f_min=2.0, f_safe=15.0)
    assert r["rows"] == 8
    assert r["frac_above_f_min"] == pytest.approx(4 / 8)  # strictly above: 2.5, 10, 15, 20
    assert r["frac_above_f_safe"] == pytest.approx(1 / 8)
    assert r["max_force_pct"]["p100"] == 20.0
    assert r["max_force_pct"]["p50"] == pytest.approx(np.percentile(f, 50))
    assert r["max_force_pct_in_contact"]["p50"] == pytest.approx(np.median([2.5, 10, 15, 20]))
    assert contact_regimes(np.zeros(3), 2.0, 15.0)["max_force_pct_in_contact"] is None


def test_report_needs_the_thresholds(store):
    from tactic.data.storage import DatasetError

    with pytest.raises(DatasetError, match="f_min"):  # synthetic metadata has no f_min
        coverage_report(store, None)
    rep = coverage_report(store, np.zeros((2, 3, 4, 7)), np.ones(2), f_min=2.0)
    assert rep["dataset_contact"]["f_safe_N"] == 15.0  # from the metadata
    assert rep["planner_candidates"]["shape"] == [2, 3, 4, 7]
    assert rep["planner_contact"]["rows"] == 2
    json.dumps(rep)  # JSON-serialisable


def test_planner_candidates_are_batches_within_the_limits():
    from tactic.envs import make
    from tactic.planners.controller import make_controller

    env = make("maze", seed=0, images=False)
    try:
        ctrl = make_controller("tactic-k", task=env.task)
        cand, force, seeds = planner_candidates(env, ctrl, states=4, seeds=(0, 1), every=2)
    finally:
        env.close()
    c = ctrl.mppi.cfg
    assert cand.shape == (4, c.n_particles, c.horizon, env.task.n_dof)
    assert force.shape == (4,) and seeds == [0, 1]
    qd = ctrl.mppi.qd_max.double().numpy()
    assert np.all(np.abs(cand) <= qd + 1e-9)
    assert np.isfinite(cand).all()
    # distinct particles, and distinct states (the planner adapts between steps)
    assert cand[0].std(0).mean() > 1e-3
    assert not np.allclose(cand[0], cand[1])


def test_cli_coverage_with_plot(store, tmp_path, capsys):
    from tactic.cli.data import main

    png = tmp_path / "cov.png"
    out = tmp_path / "cov.json"
    rc = main([
        "coverage", str(store.root), "--task", "maze", "--states", "2", "--seeds", "0",
        "--every", "3", "--f-min", "2", "--plot", str(png), "--out", str(out),
    ])  # fmt: skip
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep == json.loads(out.read_text())
    assert rep["planner"]["controller"] == "tactic-k"
    assert len(rep["outside"]["sigma"]["per_joint"]) == 7
    assert png.stat().st_size > 1000
