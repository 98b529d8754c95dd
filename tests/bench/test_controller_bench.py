"""`tactic bench controller` for every kind of controller: MPPI planners keep their breakdown,
policies and baselines get the generic figures, untrained baselines are built from their
configs."""

import math

import pytest
import torch
import yaml

from tactic.bench.planner import bench_controller

# the generic figures every controller gets
GENERIC = {
    "call_median_ms", "call_p90_ms", "call_mean_ms", "call_max_ms", "controller_median_ms",
    "controller_p90_ms", "env_step_median_ms", "env_step_p90_ms", "control_step_median_ms",
    "control_step_p90_ms", "steps_per_s",
}  # fmt: skip
# TACTIC-K's keys before bench_controller served other controllers (main at 58f94fe)
TACTIC_K_KEYS = {
    "control_step_median_ms", "control_step_p90_ms", "controller", "controller_median_ms",
    "controller_p90_ms", "cost_median_ms", "cost_p90_ms", "env_step_median_ms",
    "env_step_p90_ms", "kinematic_median_ms", "kinematic_p90_ms", "planner_median_ms",
    "planner_p90_ms", "sample_median_ms", "sample_p90_ms", "steps", "update_median_ms",
    "update_p90_ms",
}  # fmt: skip
MPPI_ONLY = {"planner_median_ms", "sample_median_ms", "cost_median_ms", "update_median_ms",
             "kinematic_median_ms", "latent_median_ms", "fraction_steps_full_model"}  # fmt: skip
TINY_TDMPC2 = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_bins=11, tactile_dim=8,
                   proprio_dim=8, image_channels=8)  # fmt: skip
TINY_PLAN = dict(num_samples=32, num_elites=4, num_pi_trajs=4, iterations=2)


def _check_generic(r: dict, steps: int) -> None:
    assert GENERIC <= set(r), GENERIC - set(r)
    assert all(math.isfinite(r[k]) and r[k] > 0 for k in GENERIC), r
    assert r["call_max_ms"] >= r["call_p90_ms"] >= r["call_median_ms"]
    assert r["control_step_median_ms"] >= r["env_step_median_ms"]
    # steps/s counts calls plus environment steps: the mean step exceeds the mean call
    assert 1e3 / r["steps_per_s"] > r["call_mean_ms"]
    assert r["steps"] == steps


def test_tactic_k_keeps_its_breakdown_keys_and_gains_the_generic_ones():
    r = bench_controller("tactic-k", steps=3)
    assert TACTIC_K_KEYS <= set(r)
    assert set(r) - TACTIC_K_KEYS == GENERIC - TACTIC_K_KEYS | {"task", "untrained"}
    assert r["planner_median_ms"] == r["call_median_ms"] and r["untrained"] is False
    _check_generic(r, 3)


def test_a_sanity_controller_gets_the_generic_figures_only():
    r = bench_controller("joint-p", steps=4, task="maze")
    _check_generic(r, 4)
    assert r["controller"] == "joint-p" and r["task"] == "maze" and not r["untrained"]
    assert not MPPI_ONLY & set(r)  # no planner breakdown for a policy


def test_a_tiny_diffusion_policy_pays_its_chunks_every_t_a_steps(tmp_path):
    from tactic.baselines.diffusion_policy.modeling import DiffusionPolicy
    from tactic.envs import make

    env = make("maze", seed=0, images=True, image_size=16)
    n, ns = env.task.n_dof, env.task.n_taxels
    env.close()
    one = {"mean": [0.0] * n, "std": [1.0] * n, "min": [-0.5] * n, "max": [0.5] * n}
    ee = {"mean": [0.0] * 3, "std": [1.0] * 3, "min": [-1.0] * 3, "max": [1.0] * 3}
    torch.manual_seed(0)
    policy = DiffusionPolicy(n_taxels=ns, n_dof=n, image_size=(16, 16), pred_horizon=8,
                             action_horizon=4, down_dims=(8, 16), step_dim=8, groups=4,
                             image_channels=(4, 8), image_dim=8, tactile_dim=4,
                             taxel_channels=2,
                             stats={"action": one, "q": one, "qd": one, "ee_pos": ee})  # fmt: skip
    path = tmp_path / "dp.ckpt"
    torch.save({"state_dict": policy.state_dict(), "hyper_parameters": dict(policy.hparams)},
               path)  # fmt: skip
    r = bench_controller("diffusion-policy", steps=5, task="maze", diffusion_policy=str(path),
                         env_options={"image_size": 16})  # fmt: skip
    _check_generic(r, 5)
    assert not MPPI_ONLY & set(r)
    assert r["render_median_ms"] > 0 and r["mask_median_ms"] > 0  # the env's own parts
    # a chunk is sampled on steps 0 and 4: the two slowest calls; the others pop the queue
    assert r["call_max_ms"] > 5 * r["call_median_ms"]


def test_untrained_build_links_the_task_sizes_into_the_config_model(tmp_path):
    from tactic.bench.untrained import SOURCE_CONFIGS, untrained_checkpoint
    from tactic.envs import make
    from tactic.models.world_model import read_checkpoint
    from tactic.robots import load_robot

    env = make("maze", seed=0, images=False)
    task = env.task
    env.close()
    robot = load_robot(task.robot, skin=task.skin)
    for name, cfg in (("tdmpc2", "tdmpc2.yaml"), ("dreamerv3", "dreamerv3.yaml")):
        out = untrained_checkpoint(name, task, (64, 64), tmp_path / f"{name}.ckpt")
        assert out[name] == str(tmp_path / f"{name}.ckpt") and out["info"]["parameters"] > 0
        hp = read_checkpoint(out[name])["hyper_parameters"]
        config = yaml.safe_load((SOURCE_CONFIGS / "maze" / cfg).read_text())
        for k, v in config["model"]["init_args"].items():
            assert hp[k] == v, (name, k)
        assert hp["horizon"] == config["data"]["init_args"]["horizon"]
        assert hp["n_taxels"] == robot.n_taxels and tuple(hp["image_size"]) == (64, 64)
        assert hp["qd_max"] == pytest.approx(robot.qd_max.tolist())
    # seeded: the same weights twice, without moving the caller's random stream
    state = torch.get_rng_state()
    a = untrained_checkpoint("tdmpc2", task, None, tmp_path / "a.ckpt", **TINY_TDMPC2)
    b = untrained_checkpoint("tdmpc2", task, None, tmp_path / "b.ckpt", **TINY_TDMPC2)
    assert torch.equal(torch.get_rng_state(), state)
    wa, wb = (read_checkpoint(x["tdmpc2"])["state_dict"] for x in (a, b))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    with pytest.raises(KeyError, match="known: \\['dreamerv3', 'tdmpc2', 'tdmpc2-cpu'\\]"):
        untrained_checkpoint("tactic", task, None, tmp_path / "c.ckpt")


def test_a_tiny_tdmpc2_runs_closed_loop_with_the_generic_figures(tmp_path):
    from tactic.bench.untrained import untrained_checkpoint
    from tactic.envs import make

    env = make("maze", seed=0, images=False)
    # 48 px: the smallest square image TD-MPC2's four convolutions take
    ckpt = untrained_checkpoint("tdmpc2", env.task, (48, 48), tmp_path / "t.ckpt", **TINY_TDMPC2)
    env.close()
    r = bench_controller("tdmpc2", steps=3, task="maze", tdmpc2=ckpt["tdmpc2"],
                         env_options={"image_size": 48}, **TINY_PLAN)  # fmt: skip
    _check_generic(r, 3)
    assert not MPPI_ONLY & set(r) and r["untrained"] is False  # a checkpoint was given


def test_untrained_flag_times_the_shipped_config_and_says_so(tmp_path, monkeypatch, capsys):
    import json

    from tactic.cli import main

    monkeypatch.setenv("TACTIC_CHECKPOINTS", str(tmp_path))  # no TD-MPC2 checkpoint anywhere
    with pytest.raises(SystemExit) as e:
        main(["bench", "controller", "--controller", "tdmpc2-cpu", "--task", "maze",
              "--steps", "1"])  # fmt: skip
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--tdmpc2 FILE" in err and "--untrained" in err
    with pytest.raises(SystemExit):  # the flag replaces the checkpoint: not both
        main(["bench", "controller", "--controller", "tdmpc2-cpu", "--task", "maze",
              "--untrained", "--tdmpc2", __file__])  # fmt: skip
    assert "give one or the other" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no untrained build"):
        bench_controller("joint-p", steps=1, untrained=True)
    r = bench_controller("tdmpc2-cpu", steps=2, task="maze", untrained=True,
                         env_options={"image_size": 48})  # fmt: skip
    _check_generic(r, 2)
    assert r["untrained"] is True and "meaningless" in r["weights"]["note"]
    assert r["weights"]["config"].endswith("configs/maze/tdmpc2.yaml")
    json.dumps(r)  # JSON-ready


def test_interleaved_benches_continue_their_own_episodes():
    from tactic.bench.planner import ControllerBench

    a, b = ControllerBench("joint-p", task="maze"), ControllerBench("straight-ee", task="maze")
    try:
        for _ in range(2):
            a.run(2)
            b.run(3)
    finally:
        a.close()
        b.close()
    ra, rb = a.result(), b.result()
    assert (ra["steps"], rb["steps"]) == (4, 6) and len(a.parts["call_ms"]) == 4
    _check_generic(ra, 4)
    _check_generic(rb, 6)
    # each continues its own episode: the states equal those of uninterrupted runs
    from tactic import keys

    for bench, n in ((a, 4), (b, 6)):
        solo = ControllerBench(bench.name, task="maze")
        try:
            solo.run(n)
        finally:
            solo.close()
        assert torch.equal(bench.td.get(keys.Q), solo.td.get(keys.Q)), bench.name
    # not vacuous: the two controllers took the arm to different states
    assert not torch.equal(a.td.get(keys.Q), b.td.get(keys.Q))
    fresh = ControllerBench("joint-p", task="maze")
    fresh.close()
    with pytest.raises(ValueError, match="no control step timed yet"):
        fresh.result()


def test_all_full_is_refused_up_front_for_a_controller_without_two_fidelity(capsys):
    from tactic.cli import main

    with pytest.raises(SystemExit) as e:
        main(["bench", "controller", "--controller", "joint-p", "--task", "maze", "--steps",
              "1", "--all-full"])  # fmt: skip
    assert e.value.code == 2 and "no two-fidelity planner" in capsys.readouterr().err
