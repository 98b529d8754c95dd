"""The hybrid goal cost of pretrained world models: the FK goal term against MuJoCo, the
latent-only limit, the kinematic wrapper, and reaching with an uninformative latent model."""

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.planners.hybrid import R_LATENT, R_Z_GOAL
from tactic.planners.hybrid_goal import (
    HybridGoalConfig,
    HybridGoalCost,
    ee_goal_distance,
    integrate_joints,
    latent_goal_energy,
    with_kinematics,
)
from tactic.planners.interfaces import LatentRolloutModel, RolloutModel
from tactic.planners.rollout import R_EE_POS, R_Q, R_QD
from tactic.robots import load_robot
from tactic.testing.fakes import RecordingLatentModel


def _mj_ee(scene, robot, q: np.ndarray) -> np.ndarray:
    """The end-effector body's position by MuJoCo's own kinematics."""
    model, data, ix = scene
    data.qpos[:] = 0
    data.qpos[ix.robot_qpos] = q
    mujoco.mj_kinematics(model, data)
    return data.xpos[model.body(robot.ee_link).id].copy()


def test_fk_goal_term_is_zero_at_the_goal_and_grows_with_distance(robot, scene):
    rng = np.random.default_rng(0)
    q_goal = np.asarray(robot.q_home) + rng.uniform(-0.3, 0.3, robot.n_dof)
    p_goal = robot.ee_pose(torch.tensor(q_goal))[0]
    cost = HybridGoalCost(robot, HybridGoalConfig(w_ee=3.0))
    qs = q_goal + rng.uniform(-0.8, 0.8, (40, robot.n_dof)) * rng.uniform(0, 1, (40, 1))
    qs[0] = q_goal
    q = torch.tensor(qs)[:, None].expand(40, 2, -1)  # (N, H, n): the last step counts
    roll = TensorDict({R_Q: q, R_LATENT: torch.zeros(40, 2, 3),
                       R_Z_GOAL: torch.zeros(40, 2, 3)}, [40, 2])  # fmt: skip
    ee = cost.terms(roll, TensorDict({keys.GOAL_POS: p_goal}, []))["ee"]
    assert ee[0].item() == 0.0  # exactly zero at the goal configuration
    # the term is w_ee times the distance MuJoCo's kinematics gives
    p_goal_mj = _mj_ee(scene, robot, q_goal)
    d_mj = np.array([np.linalg.norm(_mj_ee(scene, robot, qi) - p_goal_mj) for qi in qs])
    np.testing.assert_allclose(ee.numpy(), 3.0 * d_mj, atol=1e-5)
    # so it is monotone in the distance: sorted by MuJoCo distance, the costs are sorted
    order = np.argsort(d_mj)
    assert np.all(np.diff(ee.numpy()[order]) >= -1e-9)
    # the pure function, and the same term read from the rollout's own ee_pos
    d = ee_goal_distance(robot, torch.tensor(qs), p_goal)  # float64, as the robot
    assert torch.allclose(d.float(), ee / 3.0)
    roll.set(R_EE_POS, robot.ee_pose(q)[0])
    ee2 = cost.terms(roll, TensorDict({keys.GOAL_POS: p_goal}, []))["ee"]
    assert torch.allclose(ee2, ee) and ee2[0].item() == 0.0


def test_w_ee_zero_is_the_latent_only_cost(robot):
    torch.manual_seed(0)
    N, H = 16, 3
    roll = TensorDict(
        {R_Q: torch.randn(N, H, 7, dtype=torch.float64), R_LATENT: torch.randn(N, H, 4, 5),
         R_Z_GOAL: torch.randn(4, 5).expand(N, H, 4, 5)}, [N, H],
    )  # fmt: skip
    state = TensorDict({keys.GOAL_POS: torch.tensor([0.3, 0.0, 0.4], dtype=torch.float64)}, [])
    latent_only = HybridGoalCost(robot, HybridGoalConfig(w_ee=0.0, w_latent=2.0))(roll, state)
    z, zg = roll.get(R_LATENT)[:, -1], roll.get(R_Z_GOAL)[0, -1]
    brute = torch.stack([(z[i] - zg).abs().sum() / z[i].numel() for i in range(N)])
    assert torch.allclose(latent_only, 2.0 * brute)
    assert torch.allclose(latent_goal_energy(z, zg), brute)
    hybrid = HybridGoalCost(robot, HybridGoalConfig(w_ee=5.0, w_latent=2.0))
    d = ee_goal_distance(robot, roll.get(R_Q)[:, -1], state.get(keys.GOAL_POS))
    assert torch.allclose(hybrid(roll, state), latent_only + 5.0 * d.float())
    assert set(hybrid.last_terms) == {"latent", "ee"}
    with pytest.raises(KeyError, match="set_goal"):
        hybrid(roll.exclude(R_Z_GOAL), state)


def test_integration_and_the_kinematic_wrapper(robot):
    """A model whose rollouts hold latents only gains F_k's q_hat and the FK positions."""
    torch.manual_seed(0)
    u = torch.randn(5, 4, 7, dtype=torch.float64)
    q0 = torch.randn(7, dtype=torch.float64)
    q = integrate_joints(q0, u, 0.1)
    ref = q0.clone()
    for h in range(4):
        ref = ref + 0.1 * u[:, h]
        assert torch.allclose(q[:, h], ref)

    class LatentOnly:  # rollouts with latents and nothing kinematic
        def rollout(self, state, actions):
            z = actions.sum(-1, keepdim=True).expand(*actions.shape[:2], 3)
            return TensorDict({R_LATENT: z}, actions.shape[:2])

    wrapped = with_kinematics(LatentOnly(), robot, dt=0.1)
    assert isinstance(wrapped, RolloutModel) and not isinstance(wrapped, LatentRolloutModel)
    td = wrapped.rollout(TensorDict({keys.Q: q0}, []), u)
    assert torch.allclose(td.get(R_Q), q) and torch.equal(td.get(R_QD), u)
    assert torch.allclose(td.get(R_EE_POS), robot.ee_pose(q)[0])
    # a latent model stays one, its context calls reach it, and its own q is kept
    inner = RecordingLatentModel(dt=0.1)
    lat = with_kinematics(inner, robot, dt=0.1)
    assert isinstance(lat, LatentRolloutModel)
    lat.reset()
    lat.set_goal(TensorDict({}, []))
    assert inner.calls_by_name["reset"] == 1 and inner.calls_by_name["set_goal"] == 1
    own = lat.rollout(TensorDict({keys.Q: q0}, []), u)
    assert torch.allclose(own.get(R_Q), q) and R_EE_POS in own.keys()
    # HybridGoalCost integrates qd itself when a rollout has no joints
    cost = HybridGoalCost(robot, HybridGoalConfig(w_ee=1.0), dt=0.1)
    bare = TensorDict({R_QD: u, R_LATENT: torch.zeros(5, 4, 2), R_Z_GOAL: torch.zeros(5, 4, 2)},
                      [5, 4])  # fmt: skip
    st = TensorDict({keys.Q: q0, keys.GOAL_POS: robot.ee_pose(q[0, -1])[0]}, [])
    ee = cost.terms(bare, st)["ee"]
    assert ee[0].item() == 0.0 and (ee[1:] > 0).all()


# ---------------------------------------------------------------------------- reaching


def _reach(controller, robot, q0, p_goal, steps, dt, rgb):
    """Closed loop on the kinematics: q_{t+1} = q_t + dt u_t, a constant camera image."""
    q = q0.clone()
    goal_obs = TensorDict({keys.OBS: {"rgb": rgb, "q": q0}}, [])
    controller.reset(goal_observation=goal_obs)
    n = robot.n_dof
    for _ in range(steps):
        td = TensorDict(
            {keys.OBS: {"rgb": rgb, "q": q.float(), "qd": torch.zeros(n),
                        "tactile": torch.zeros(robot.n_taxels)},
             keys.GOAL: {"ee_pos": p_goal.float()}}, [],
        )  # fmt: skip
        controller(td)
        q = q + dt * td.get(keys.ACTION).double()
    return float((robot.ee_pose(q)[0] - p_goal).norm())


@pytest.fixture(scope="module")
def uninformative():
    """A random (untrained) V-JEPA 2-AC predictor seeing one constant image: its latent goal
    energy carries no information about the goal position."""
    pytest.importorskip("transformers")
    from tactic.testing.models import tiny_vjepa_ac

    torch.manual_seed(0)
    return tiny_vjepa_ac(frame_stride=1).eval()


@pytest.mark.parametrize("planner", ["cem", "mppi"])
def test_hybrid_reaches_the_goal_where_the_latent_cost_is_uninformative(robot, uninformative,
                                                                       planner):  # fmt: skip
    from tactic.planners.cem import CEM, CEMConfig
    from tactic.planners.controller import PlannerModule
    from tactic.planners.mppi import MPPI, MPPIConfig
    from tactic.planners.shaping import ShapingConfig
    from tactic.planners.vjepa import VJEPARollout

    bot = load_robot("kinova3").float()  # the planner's copy (the fixture stays float64)
    dt = 0.05
    q0 = torch.tensor(robot.q_home, dtype=torch.float64)
    q_goal = q0 + torch.tensor([0.3, 0.3, 0.0, 0.3, 0.0, 0.3, 0.0], dtype=torch.float64)
    p_goal = robot.ee_pose(q_goal)[0]
    start = float((robot.ee_pose(q0)[0] - p_goal).norm())  # 0.195 m
    rgb = torch.full((16, 16, 3), 128, dtype=torch.uint8)

    def run(w_ee):
        model = VJEPARollout(bot, uninformative, control_dt=dt)
        cost = HybridGoalCost(bot, HybridGoalConfig(w_ee=w_ee), dt=model.frame_dt)
        if planner == "cem":
            plan = CEM(bot, model, cost, CEMConfig(horizon=3, n_samples=32, iterations=2, seed=0))
        else:
            off = ShapingConfig(use_shaping=False, use_qp=False)
            cfg = MPPIConfig(horizon=3, dt=model.frame_dt, n_particles=32, w_smooth=0.0,
                             init_std=20.0, shaping=off)  # fmt: skip
            plan = MPPI(bot, model, cost.step_cost, cfg, terminal=cost.mppi_terminal())
        ctrl = PlannerModule(plan, [keys.Q, keys.RGB, keys.GOAL_POS], goal_keys=[keys.GOAL_POS])
        assert ctrl.needs_goal_observation
        return _reach(ctrl, robot, q0, p_goal, 20, dt, rgb)

    hybrid, latent = run(w_ee=1.0), run(w_ee=0.0)
    print(f"{planner}: start {start:.3f} m, hybrid {hybrid:.4f} m, latent only {latent:.3f} m")
    # the hybrid reaches the goal (2 cm); the latent energy alone does not lead there
    assert hybrid < 0.02, (hybrid, latent, start)
    assert latent > 0.04, (hybrid, latent, start)
