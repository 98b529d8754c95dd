"""World-model gates (tactic.bench.gates): exact simulator replay, the statistics, and the
gates' pipeline on a kinematic controller (fast) and, marked slow, the shipped model."""

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict

from tactic import keys
from tactic.bench import gates


@pytest.fixture(scope="module")
def env():
    from tactic.envs import make

    e = make("maze-v0", seed=3, images=False)
    yield e
    e.close()


def _advance(env, actions):
    obs = []
    for u in actions:
        td = env._step(TensorDict({keys.ACTION: u}, []))
        obs.append(torch.cat([td.get(keys.Q), td.get(keys.QD), td.get(keys.TACTILE)]))
    return torch.stack(obs)


def _actions(seed, n=8, scale=0.4):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 7, generator=g) * 2 - 1) * scale


def test_replay_is_exact_and_leaves_the_episode_as_it_was(env):
    env.set_seed(3)
    env.reset()
    _advance(env, _actions(0))  # somewhere inside an episode, the arm moving
    snap = gates.SimSnapshot.take(env)
    cand = _actions(1)
    first = gates.replay(env, cand, snap)
    assert first == gates.replay(env, cand, snap)  # the same candidate, the same outcome
    assert first != gates.replay(env, _actions(2), snap)
    # the episode continues exactly as if no candidate had been replayed
    after_replays = _advance(env, _actions(5))
    snap.restore(env)
    plain = _advance(env, _actions(5))
    assert torch.equal(after_replays, plain)
    # and the outcome is what stepping the env itself gives
    snap.restore(env)
    _advance(env, cand)
    assert env.goal_error()[0] == first["goal_dist"]


def test_rank_statistics_match_scipy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=40)
    b = a + rng.normal(size=40)
    a[[3, 7, 9]] = a[0]  # ties get average ranks
    b[[1, 2]] = b[5]
    np.testing.assert_allclose(gates.rankdata(a), stats.rankdata(a))
    assert gates.spearman(a, b) == pytest.approx(stats.spearmanr(a, b).statistic, abs=1e-12)
    assert np.isnan(gates.spearman(np.ones(5), np.arange(5.0)))
    s = gates.summarize([1.0, 0.5, float("nan"), -0.5])
    assert s["n"] == 3 and s["n_undefined"] == 1 and s["mean"] == pytest.approx(1 / 3)
    assert s["frac_positive"] == pytest.approx(2 / 3) and s["ci95"][0] < s["mean"]


def test_spread_and_error_helpers():
    z = torch.tensor([[0.0, 1.0], [2.0, 1.0]])
    assert gates.candidate_spread(z) == pytest.approx(float(torch.tensor([0.0, 2.0]).std()) / 2)
    err = gates.latent_rms(torch.zeros(3, 4), torch.full((3, 4), 2.0))
    assert torch.allclose(err, torch.full((3,), 2.0))


@pytest.fixture(scope="module")
def kinematic_episode(env):
    """Two recorded planning states of TACTIC-K (12 candidates) in one closed loop."""
    from tactic.planners.controller import make_controller
    from tactic.planners.mppi import MPPIConfig

    ctrl = make_controller("tactic-k", task=env.task, mppi=MPPIConfig(n_particles=12))
    ep = gates.record_states(env, ctrl, seed=3, n_states=2, every=3, start=2)
    return ctrl, ep


def test_recording_draws_the_planners_batch_and_does_not_disturb_it(env, kinematic_episode):
    from tactic.planners.controller import make_controller
    from tactic.planners.mppi import MPPIConfig

    ctrl, ep = kinematic_episode
    assert [s.step for s in ep.states] == [2, 5]
    assert len(ep.actions) == 5 + ctrl.mppi.cfg.horizon  # the last state's horizon of truth
    s = ep.states[0]
    assert s.candidates.shape == (12, 8, 7)
    assert {"full/ee_pos", "full/total"} <= set(s.scores)  # F_k alone: one fidelity
    assert all(v.shape == (12,) for v in s.scores.values())
    # the same closed loop without recording executes the same actions
    plain = make_controller("tactic-k", task=env.task, mppi=MPPIConfig(n_particles=12))
    env.set_seed(3)
    td = env.reset()
    plain.reset()
    for a in ep.actions:
        td = plain(td)
        assert torch.equal(td.get(keys.ACTION), a)
        td = env.step(td)["next"]


def test_a_model_whose_cost_is_the_outcome_passes_the_ranking_gate(env, kinematic_episode):
    _, ep = kinematic_episode
    # the env is still on this episode's layout and goal (seed 3)
    scores = []
    for s in ep.states:  # an oracle: every candidate's true goal distance as its cost
        oracle = [gates.replay(env, u, s.snapshot)["goal_dist"] for u in s.candidates]
        scores.append({"oracle": torch.tensor(oracle), "minus": -torch.tensor(oracle)})
    outcomes = gates.replay_outcomes(env, ep, 6, torch.Generator().manual_seed(0))
    assert all(len(o["idx"]) == 6 for o in outcomes)
    r = gates.ranking_signal(scores, outcomes, outcome_keys=("goal_dist",))
    assert r["oracle"]["goal_dist"]["mean"] == pytest.approx(1.0)
    assert r["minus"]["goal_dist"]["mean"] == pytest.approx(-1.0)


def test_cli_refuses_an_unknown_controller(capsys):
    from tactic.cli.bench import main

    with pytest.raises(SystemExit) as e:
        main(["world-model-gates", "--controller", "nope"])
    assert e.value.code == 2 and "known:" in capsys.readouterr().err


@pytest.mark.slow
def test_gates_of_the_shipped_model_at_a_tiny_size():
    r = gates.bench_gates("tactic", seeds=(0,), states=2, candidates=3, progress=False)
    assert r["states"] == 2 and r["replayed_per_state"] == 3
    sens = r["sensitivity"]["full"]
    assert sens["latent_spread"] > 0 and sens["latent_error"] > 0
    assert set(r["errors"]["latent_rms_error"]) == {"step_1", "step_2", "step_4", "step_8"}
    assert "full/goal" in r["ranking"] and "draft/goal" in r["ranking"]


def test_modality_variance_shares_add_up_and_follow_the_segments():
    import torch

    from tactic.bench.gates import modality_variance

    g = torch.Generator().manual_seed(0)
    z = torch.randn(500, 10, generator=g, dtype=torch.float64)
    z[:, :6] *= 0.1  # "images": 6 quiet dims; "proprio": 4 loud ones
    seg = {"images": slice(0, 6), "proprio": slice(6, 10)}
    out = modality_variance(z, seg)
    var = z.var(0)
    assert out["images"]["variance_share"] == pytest.approx(float(var[:6].sum() / var.sum()))
    assert sum(v["variance_share"] for v in out.values()) == pytest.approx(1.0)
    assert out["proprio"]["dims_share"] == 0.4 and out["proprio"]["variance_share"] > 0.9


def test_latent_segments_of_the_encoder_cover_the_latent():
    from tactic.bench.gates import latent_segments
    from tactic.testing.models import SyntheticWindowDataModule, tiny_world_model

    enc = tiny_world_model(SyntheticWindowDataModule()).encoder
    seg = latent_segments(enc)
    assert list(seg)[-1] == "proprio" and seg["proprio"].stop == enc.latent_dim
    assert sum(s.stop - s.start for s in seg.values()) == enc.latent_dim


def test_cost_influence_names_the_term_that_moves_the_weights():
    n = 50
    ramp = torch.linspace(0, 1, n, dtype=torch.float64)
    flat = torch.full((n,), 3.0, dtype=torch.float64)  # the same for every candidate
    tiny = 1e-6 * torch.randn(n, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    sc = {"full/ee_pos": 10 * ramp, "full/goal": flat, "full/value": tiny}
    sc["full/total"] = sc["full/ee_pos"] + sc["full/goal"] + sc["full/value"] + 0.5 * ramp.flip(0)
    inf = gates.cost_influence([sc, sc], temperature=0.05)
    assert inf["states"] == 2 and inf["ee_pos"]["decides"] == 1.0
    assert inf["goal"]["tv"]["mean"] == pytest.approx(0.0, abs=1e-12)  # a constant changes nothing
    assert inf["value"]["tv"]["mean"] < 1e-3
    assert 0 < inf["smooth"]["tv"]["mean"] < inf["ee_pos"]["tv"]["mean"]  # J - the terms
    # by hand: removing ee_pos leaves the flipped ramp, whose best candidate is the other end
    from tactic.planners.mppi import mppi_weights

    w = mppi_weights(sc["full/total"], 0.05)
    w_k = mppi_weights(sc["full/total"] - sc["full/ee_pos"], 0.05)
    assert inf["ee_pos"]["tv"]["mean"] == pytest.approx(0.5 * float((w - w_k).abs().sum()))


def test_kinematic_gates_without_replay_report_the_influence(kinematic_episode):
    _, ep = kinematic_episode
    inf = gates.cost_influence([s.scores for s in ep.states], 0.05)
    assert inf["states"] == len(ep.states) and "ee_pos" in inf
    assert sum(v["decides"] for k, v in inf.items() if k != "states") == pytest.approx(1.0)


def test_gates_with_no_replay_skip_the_ranking_only():
    from tactic.planners.mppi import MPPIConfig

    r = gates.bench_gates("tactic-k", task="maze-v0", seeds=(3,), states=2, candidates=0,
                          every=3, progress=False, mppi=MPPIConfig(n_particles=12))  # fmt: skip
    assert r["states"] == 2 and r["replayed_per_state"] == 0 and "ranking" not in r
    assert r["influence"]["states"] == 2 and "ee_pos" in r["influence"]


def _sweep_states(n_states=6, n=30, seed=0):
    """States whose goal term is the outcome and whose value term is anti-correlated noise."""
    g = torch.Generator().manual_seed(seed)
    scores, outcomes = [], []
    for _ in range(n_states):
        dist = torch.rand(n, generator=g, dtype=torch.float64)
        goal = 2.0 * dist  # ranks the candidates like the outcome
        value = -dist + 0.1 * torch.rand(n, generator=g, dtype=torch.float64)
        other = torch.rand(n, generator=g, dtype=torch.float64)
        scores.append({"full/goal": goal, "full/value": value, "full/total": goal + value + other})
        force = np.where(dist.numpy() < 0.2, 50.0, 1.0)  # the nearest candidates press hard
        outcomes.append({"idx": torch.arange(n), "goal_dist": dist.numpy(), "max_force": force})
    return scores, outcomes


def test_weight_sweep_matches_a_hand_computation_and_prefers_the_informative_term():
    from tactic.planners.mppi import mppi_weights

    scores, outcomes = _sweep_states()
    r = gates.weight_sweep(scores, outcomes, {"goal": [0, 1, 4], "value": [0, 1]}, 0.1,
                           force_slack=1e9)  # fmt: skip
    assert r["states"] == 6 and len(r["points"]) == 6 and r["replayed_per_state"] == 30
    assert r["current"]["factors"] == {"goal": 1.0, "value": 1.0}
    assert r["best"]["factors"] == {"goal": 4.0, "value": 0.0}  # more outcome, no noise
    # by hand, the point (goal 0, value 1): J - goal
    regret = []
    for sc, o in zip(scores, outcomes, strict=True):
        w = mppi_weights(sc["full/total"] - sc["full/goal"], 0.1)
        regret.append(float(w @ torch.as_tensor(o["goal_dist"])) - o["goal_dist"].min())
    point = next(p for p in r["points"] if p["factors"] == {"goal": 0.0, "value": 1.0})
    assert point["goal_regret"]["mean"] == pytest.approx(np.mean(regret))
    assert point["spearman_goal"]["mean"] < r["best"]["spearman_goal"]["mean"]
    assert r["best"]["goal_regret"]["mean"] < r["current"]["goal_regret"]["mean"] < 0.5
    paired = r["best"]["regret_vs_current"]
    assert paired["mean"] == pytest.approx(
        r["best"]["goal_regret"]["mean"] - r["current"]["goal_regret"]["mean"]
    )
    assert r["current"]["regret_vs_current"]["mean"] == 0.0


def test_weight_sweep_does_not_buy_reach_with_force():
    scores, outcomes = _sweep_states()
    r = gates.weight_sweep(scores, outcomes, {"goal": [1, 8]}, 0.1, force_slack=1.1)
    # the sharper goal weight reaches nearer but onto the hard-pressing candidates
    sharp = next(p for p in r["points"] if p["factors"]["goal"] == 8.0)
    assert sharp["max_force"] > 1.1 * r["current"]["max_force"]
    assert r["best"]["factors"] == {"goal": 1.0}
    with pytest.raises(KeyError, match="planner's terms"):
        gates.weight_sweep(scores, outcomes, {"ee_pos": [1]}, 0.1)


def test_cli_sweep_needs_replayed_candidates(capsys):
    from tactic.cli.bench import main

    with pytest.raises(SystemExit):
        main(["world-model-gates", "--controller", "tactic-k", "--candidates", "0",
              "--sweep", "goal=1,2"])  # fmt: skip
    assert "--candidates > 0" in capsys.readouterr().err
