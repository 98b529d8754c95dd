"""The V-JEPA 2-AC planners: the rollout model's frame context, CEM, the registered
controllers built from a checkpoint of the task's group, and an episode on a real task."""

import dataclasses

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("transformers")

from tactic import keys  # noqa: E402
from tactic.checkpoints import ENV_VAR  # noqa: E402
from tactic.planners.cem import CEM, CEMConfig, cem_refit  # noqa: E402
from tactic.planners.controller import CONTROLLERS, default_task, make_controller  # noqa: E402
from tactic.planners.hybrid import R_LATENT, R_Z_GOAL  # noqa: E402
from tactic.planners.interfaces import LatentRolloutModel, Planner  # noqa: E402
from tactic.planners.rollout import R_EE_POS, R_Q  # noqa: E402
from tactic.planners.vjepa import HeldPlanner, VJEPARollout  # noqa: E402
from tactic.robots import load_robot  # noqa: E402
from tactic.testing.fakes import JointIntegrator  # noqa: E402
from tactic.testing.models import tiny_vjepa_ac  # noqa: E402

VARIANTS = ("vjepa-cem", "vjepa-cem-hybrid", "vjepa-mppi", "vjepa-mppi-hybrid")


# ---------------------------------------------------------------------------- CEM
def test_cem_refit_against_brute_force():
    torch.manual_seed(0)
    u, J = torch.randn(20, 3, 2), torch.randn(20)
    mean, std, idx = cem_refit(u, J, 5)
    best = sorted(range(20), key=lambda i: float(J[i]))[:5]
    assert sorted(idx.tolist()) == sorted(best)
    e = u[best]
    assert torch.allclose(mean, e.mean(0)) and torch.allclose(std, e.std(0, unbiased=False))


def test_cem_converges_stays_in_bounds_and_is_reproducible():
    robot = load_robot("kinova3").float()
    target = torch.tensor([0.2, -0.1, 0.0, 0.3, 0.0, -0.2, 0.1])

    def cost(roll, state):
        return (roll.get(R_Q)[:, -1] - target).square().sum(-1)

    state = TensorDict({keys.Q: torch.zeros(7)}, [])
    cfg = CEMConfig(horizon=2, n_samples=64, iterations=6, seed=3, speed_fraction=0.5)
    cem = CEM(robot, JointIntegrator(dt=0.5), cost, cfg)
    assert isinstance(cem, Planner)
    a = cem.step(state)
    assert a.shape == (1, 7) and (a.abs() <= 0.5 * robot.qd_max + 1e-6).all()
    assert float(cost(JointIntegrator(0.5).rollout(state, cem.last_plan[None]), state)) < 1e-2
    # warm start: the next mean is the plan shifted by one step
    assert torch.equal(cem.mean[0], cem.last_plan[1])
    again = CEM(robot, JointIntegrator(dt=0.5), cost, cfg)
    assert torch.equal(again.step(state), a)  # the same seed, the same plan
    cem.reset()
    assert torch.equal(cem.step(state), a)  # reset re-seeds the stream
    held = CEM(robot, JointIntegrator(dt=0.5), cost, dataclasses.replace(cfg, n_execute=3))
    assert torch.equal(held.step(state), a.expand(3, -1))  # the first action held 3 steps
    with pytest.raises(ValueError, match="top_k"):
        CEM(robot, JointIntegrator(), cost, CEMConfig(top_k=0))


# ---------------------------------------------------------------------------- rollout model
def _obs(step: int, n: int = 7) -> TensorDict:
    rgb = torch.full((16, 16, 3), 10 * step, dtype=torch.uint8)
    q = torch.full((n,), 0.01 * step)
    return TensorDict({keys.OBS: {"rgb": rgb, "q": q}}, [])


def test_rollout_context_frames_and_actions():
    """Frames ``stride`` rows apart ending at the newest; the mean executed action between."""
    torch.manual_seed(0)
    model = tiny_vjepa_ac(frame_stride=2, context=4, horizon=4).eval()  # c = 2 frames
    robot = load_robot("kinova3").float()
    r = VJEPARollout(robot, model, control_dt=0.025)
    assert isinstance(r, LatentRolloutModel) and r.frame_dt == 0.05 and r.c == 2
    r.observe(_obs(0))
    z, q, a = r.context()  # one row: the first frame repeated, zero action
    assert z.shape == (1, 2, model.tokens_per_frame, model.latent_dim)
    assert torch.equal(z[0, 0], z[0, 1]) and torch.equal(a, torch.zeros(1, 1, 7))
    acts = [torch.full((7,), float(k + 1)) for k in range(4)]
    for k in range(1, 5):
        r.observe(_obs(k), acts[k - 1])
    z, q, a = r.context()  # rows 2 and 4; actions 3 and 4 ran between them
    assert torch.allclose(q[0, :, 0], torch.tensor([0.02, 0.04]))
    assert torch.allclose(a[0, 0], torch.full((7,), 3.5))
    assert torch.equal(z[0, 1], model.encode_frames(_obs(4).get(keys.RGB)))
    assert len(r._rgb) == 3  # only the rows a context spans are kept
    # a rollout: kinematic entries at the frame rate, latents, the goal latent
    r.set_goal(_obs(9))
    u = torch.randn(5, 3, 7)
    state = TensorDict({keys.Q: torch.full((7,), 0.04)}, [])
    td = r.rollout(state, u)
    assert td.batch_size == (5, 3)
    assert torch.allclose(td.get(R_Q)[:, 0], 0.04 + 0.05 * u[:, 0])
    assert torch.allclose(td.get(R_EE_POS), robot.ee_pose(td.get(R_Q))[0])
    assert td.get(R_LATENT).shape == (5, 3, model.tokens_per_frame, model.latent_dim)
    assert torch.equal(td.get(R_Z_GOAL)[2, 1], r.z_goal)
    want = model.rollout(z, q, a, u, td.get(R_Q))
    assert torch.allclose(td.get(R_LATENT), want)
    r.reset()
    assert r.z_goal is None and not r._rgb
    with pytest.raises(KeyError, match="RGB"):
        r.observe(TensorDict({keys.OBS: {"q": torch.zeros(7)}}, []))


def test_held_planner_repeats_the_first_action():
    class Two:
        robot, model = load_robot("kinova3").float(), JointIntegrator()

        def reset(self):
            pass

        def step(self, state):
            return torch.stack([torch.ones(7), 2 * torch.ones(7)])

    held = HeldPlanner(Two(), 4)
    assert isinstance(held, Planner)
    from tactic.planners.costs import KinematicCost
    from tactic.planners.mppi import MPPI

    bot = load_robot("kinova3").float()
    assert isinstance(MPPI(bot, JointIntegrator(), KinematicCost(bot)), Planner)  # both are
    assert torch.equal(held.step(None), torch.ones(4, 7))


# ---------------------------------------------------------------------------- controllers
@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A checkpoint store holding a tiny predictor as the ``maze`` group's ``vjepa_ac``."""
    from tactic.data.datamodule import EpisodeDataModule
    from tactic.testing.data import make_synthetic_dataset
    from tactic.testing.models import quiet_trainer

    root = make_synthetic_dataset(tmp_path_factory.mktemp("ds") / "syn", rows=(20, 16, 24, 18))
    dm = EpisodeDataModule(str(root), context=2, horizon=4, batch_size=2)
    torch.manual_seed(0)
    model = tiny_vjepa_ac(stats=dm.stats, frame_stride=2, context=2, horizon=4)
    trainer = quiet_trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(model, dm)
    d = tmp_path_factory.mktemp("store")
    for group in ("maze", "reach"):  # both tasks' arms have 7 joints
        (d / group).mkdir()
        trainer.save_checkpoint(d / group / "vjepa_ac_cpu.ckpt")
    return d


def test_every_variant_is_registered_and_found_in_the_task_group(store, monkeypatch):
    from tactic.envs.task import TaskSpec

    assert set(VARIANTS) <= set(CONTROLLERS.names())
    task = dataclasses.replace(default_task(), checkpoints="maze")
    monkeypatch.setenv(ENV_VAR, str(store))
    for name in VARIANTS:
        assert CONTROLLERS[name].uses_images
        ctrl = make_controller(name, task=task)
        assert ctrl.needs_goal_observation and keys.RGB in ctrl.in_keys
        w_ee = ctrl.mppi.cost.cfg.w_ee if "cem" in name else None
        if "cem" in name:
            assert (w_ee > 0) == name.endswith("hybrid")
            assert ctrl.mppi.cfg.n_execute == 2  # the first action held for one frame
    # a task whose group has no predictor is refused, naming where it looked
    other = dataclasses.replace(task, checkpoints="granular")
    with pytest.raises(FileNotFoundError, match="granular"):
        make_controller("vjepa-cem", task=other)
    # the hybrid needs the goal end-effector position among the task's goal keys
    no_pos = dataclasses.replace(task, goal_keys=(keys.GOAL_Q,))
    with pytest.raises(ValueError, match="ee_pos"):
        make_controller("vjepa-cem-hybrid", task=no_pos)
    make_controller("vjepa-cem", task=no_pos)  # the latent-only planner does not
    # a predictor trained for another arm is refused
    six = TaskSpec("six", "kinova3", 6, 22, checkpoints="maze")
    with pytest.raises((ValueError, TypeError)):
        make_controller("vjepa-cem", task=six)
    with pytest.raises(TypeError, match="mppi"):
        make_controller("vjepa-cem", task=task, mppi=None)


@pytest.mark.parametrize(
    "task, name",
    [("maze", "vjepa-cem-hybrid"), ("maze", "vjepa-mppi-hybrid"), ("reach", "vjepa-cem-hybrid")],
)
def test_an_episode_on_a_task(store, monkeypatch, task, name):
    """A few control steps of the registered controller on a real task with images: the goal
    image comes from the task's goal observation, actions are finite and within limits."""
    from tactic.envs import ENVS, make
    from tactic.eval.runner import run_episode

    if task not in ENVS:
        pytest.skip(f"task {task!r} is not registered")
    monkeypatch.setenv(ENV_VAR, str(store))
    env = make(task, seed=0, images=True, max_steps=5)
    robot = load_robot(env.task.robot, skin=env.task.skin)
    td = env.reset()
    # the goal position is the hand's at the goal configuration: the FK term vanishes there
    p = robot.ee_pose(td.get(keys.GOAL_Q).double())[0]
    assert float((p.float() - td.get(keys.GOAL_POS)).norm()) < 1e-5
    try:
        small = {"cem": CEMConfig(horizon=2, n_samples=16, iterations=2, n_execute=2)}
        if "mppi" in name:
            from tactic.planners.mppi import MPPIConfig

            small = {"mppi": MPPIConfig(horizon=2, n_particles=16, w_smooth=0.0)}
        ctrl = make_controller(name, task=env.task, **small)
        tr = run_episode(env, ctrl, seed=0)
    finally:
        env.close()
    acts = torch.tensor(tr.arrays()["actions"])
    assert tr.steps == 5 and torch.isfinite(acts).all()
    limit = robot.qd_max.float()
    assert (acts.abs() <= limit + 1e-5).all()
    assert torch.equal(acts[0], acts[1])  # held for one frame (stride 2), then replanned
    rollout = ctrl.mppi.model if "cem" in name else ctrl.mppi.planner.model
    assert rollout.z_goal is not None


@pytest.mark.slow  # ~20 s: the eval CLI, a worker, a rendered task
def test_tactic_eval_runs_a_vjepa_controller(store, tmp_path):
    """``tactic eval --controller vjepa-cem-hybrid --world-model FILE`` on a real task: the
    checkpoint option reaches the builder and its hash enters the episode's provenance."""
    import csv
    import json

    from tactic.cli import main
    from tactic.eval.provenance import sha256_file

    ckpt = store / "maze" / "vjepa_ac_cpu.ckpt"
    out = tmp_path / "run"
    argv = ["eval", "--task", "maze", "--controller", "vjepa-cem-hybrid", "--episodes", "1",
            "--max-steps", "2", "--world-model", str(ckpt), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 1 and rows[0]["controller"] == "vjepa-cem-hybrid"
    assert "vjepa-cem-hybrid" in json.loads((out / "results.json").read_text())["controllers"]
    recorded = " ".join(p.read_text() for p in out.rglob("*.json"))
    assert sha256_file(ckpt) in recorded  # the checkpoint's hash is in the provenance
