"""MPPI update rules, the kinematic rollout model, costs and the receding-horizon loop."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.planners.controller import CONTROLLERS, PlannerModule, make_controller
from tactic.planners.costs import (
    KinematicCost,
    KinematicCostConfig,
    discounted_sum,
    ee_pose_cost,
    joint_limit_cost,
    spring_forces,
)
from tactic.planners.mppi import MPPI, MPPIConfig, mppi_weights, update_covariance, update_mean
from tactic.planners.rollout import R_CONTACT_JN, R_EE_POS, R_Q, KinematicRollout


@pytest.fixture(scope="module")
def robot32():
    from tactic.robots import load_robot

    return load_robot("kinova3").float()


def _state(q, forces=None, goal_pos=None, goal_quat=(1.0, 0, 0, 0)):
    td = TensorDict(
        {
            keys.OBS: {
                "q": torch.as_tensor(q, dtype=torch.float32),
                "qd": torch.zeros(7),
                "tactile": torch.zeros(22) if forces is None else torch.as_tensor(forces).float(),
            }
        },
        batch_size=[],
    )
    if goal_pos is not None:
        td.set(keys.GOAL_POS, torch.as_tensor(goal_pos, dtype=torch.float32))
        td.set(keys.GOAL_QUAT, torch.as_tensor(goal_quat, dtype=torch.float32))
    return td


def test_weights_are_stable_and_normalised():
    J = torch.tensor([1e6, 1e6 + 1, 1e6 + 50], dtype=torch.float64)
    w = mppi_weights(J, temperature=0.1)
    assert torch.isfinite(w).all() and w.sum().item() == pytest.approx(1.0)
    assert w[0] > w[1] > w[2]
    # without normalisation: exp(-(J - min)/beta) exactly
    w2 = mppi_weights(J, temperature=10.0, normalize=False)
    ref = torch.exp(-(J - J.min()) / 10.0)
    assert torch.allclose(w2, ref / ref.sum())


def test_mean_and_covariance_updates():
    mu = torch.zeros(4, 2)
    u = torch.stack([torch.ones(4, 2), -torch.ones(4, 2)])
    w = torch.tensor([0.75, 0.25])
    assert torch.allclose(update_mean(mu, u, w, 1.0), torch.full((4, 2), 0.5))
    assert torch.allclose(update_mean(mu, u, w, 0.5), torch.full((4, 2), 0.25))
    eta = torch.randn(5, 3, 2, dtype=torch.float64)
    w = torch.softmax(torch.randn(5, dtype=torch.float64), 0)
    cov = torch.eye(2, dtype=torch.float64)
    new = update_covariance(cov, eta, w, 0.5, 0.01, full=True)
    ref = sum(w[j] * eta[j, i, :, None] @ eta[j, i, None, :] for j in range(5) for i in range(3))
    assert torch.allclose(new, 0.5 * cov + 0.5 * ref / 3 + 0.01 * torch.eye(2).double())
    diag = update_covariance(cov, eta, w, 0.5, 0.01, full=False)
    assert torch.allclose(diag, torch.diag(torch.diagonal(new)))


def test_cost_terms_against_hand_values():
    q_min, q_max = torch.tensor([-1.0, -2.0]), torch.tensor([1.0, 2.0])
    # margins 0.05 and 0.1: q = (0.97, -1.95) overshoots (0.02, 0.05)
    c = joint_limit_cost(torch.tensor([0.97, -1.95]), q_min, q_max)
    assert c.item() == pytest.approx(0.02**2 + 0.05**2, rel=1e-5)
    rot = torch.tensor(
        [[math.cos(0.3), -math.sin(0.3), 0], [math.sin(0.3), math.cos(0.3), 0], [0, 0, 1.0]]
    )
    cp, cr = ee_pose_cost(torch.tensor([0.1, 0, 0]), rot, torch.zeros(3), torch.eye(3), 0.1, 1.0)
    assert cp.item() == pytest.approx(1.0)
    # ||I - R||_F^2 = 4 (1 - cos theta) for a rotation by theta
    assert cr.item() == pytest.approx(4 * (1 - math.cos(0.3)), rel=1e-5)
    assert discounted_sum(torch.ones(1, 3), 0.5).item() == pytest.approx(1.75)


def test_rotation_cost_equals_its_definition_and_goal_quaternions_are_normalised():
    from tactic.planners.costs import goal_rotation, quat_to_matrix

    gen = torch.Generator().manual_seed(4)
    quats = torch.nn.functional.normalize(
        torch.randn(6, 4, generator=gen, dtype=torch.float64), dim=-1
    )
    R = quat_to_matrix(quats)  # (6, 3, 3) rotations
    Rg = goal_rotation(quats[0], R)
    eye = torch.eye(3, dtype=torch.float64)
    ref = (eye - Rg.mT @ R).square().sum((-1, -2))  # ||I - R_g^T R||_F^2, as in the paper
    _, c_rot = ee_pose_cost(torch.zeros(6, 3), R, torch.zeros(3), Rg, 0.1, 1.0)
    torch.testing.assert_close(c_rot, ref, atol=1e-12, rtol=0)
    # near the goal in float32 the cost stays non-negative and close to the exact value
    tiny = quat_to_matrix(torch.tensor([1.0, 1e-4, 0.0, 0.0], dtype=torch.float64))[None]
    _, c32 = ee_pose_cost(torch.zeros(1, 3), tiny.float(), torch.zeros(3), eye.float())
    exact = (eye - tiny).square().sum((-1, -2))
    assert float(c32) >= 0 and abs(float(c32) - float(exact)) < 1e-9
    # a scaled quaternion is the same goal; a zero one is an error
    torch.testing.assert_close(goal_rotation(3.0 * quats[1], R), goal_rotation(quats[1], R))
    with pytest.raises(ValueError, match="non-zero"):
        goal_rotation(torch.zeros(4), R)


def test_spring_forces_compression_and_release():
    # one particle, one contact, joint motion 1D: Jn = [1] so dx_n = dq
    jn = torch.ones(1, 4, 1, 1)
    dq = torch.tensor([[[-0.01], [-0.01], [0.03], [-0.01]]])  # into, into, away, into
    f = spring_forces(jn, dq, torch.tensor([2.0]), k_spr=100.0, f_max=5.0)
    # delta: 0.02 -> 0.03 -> 0.04 -> max(0, 0.01) -> 0.02
    assert torch.allclose(f[0, :, 0], torch.tensor([3.0, 4.0, 1.0, 2.0]))


def test_spring_forces_match_the_clamped_recursion():
    """The closed form equals the step-by-step scan, releases included (delta hits 0)."""
    gen = torch.Generator().manual_seed(3)
    jn = torch.randn(5, 12, 3, 7, generator=gen, dtype=torch.float64)
    dq = 0.01 * torch.randn(5, 12, 7, generator=gen, dtype=torch.float64)
    f0 = torch.tensor([0.5, 4.0, 40.0], dtype=torch.float64)  # the last one hits f_max
    k_spr, f_max = 200.0, 10.0
    f = spring_forces(jn, dq, f0, k_spr, f_max)
    dx = torch.einsum("nhkj,nhj->nhk", jn, dq)
    delta = (f0.clamp(0, f_max) / k_spr).expand(5, 3)
    ref = []
    for i in range(12):
        delta = (delta - dx[:, i]).clamp(min=0)
        ref.append(k_spr * delta)
    ref = torch.stack(ref, 1)
    assert bool((ref == 0).any()) and bool((ref > 0).any())  # both regimes occur
    torch.testing.assert_close(f, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("f_meas", [20.0, 30.0, 60.0])
def test_c_active_represents_measured_forces_above_f_safe(robot32, f_meas):
    """Holding still against a contact measured above F_safe costs [f - F_safe]^2 per step
    (the old 0.05 m compression bound modelled every such contact as 11.3 N: cost 0)."""
    q0 = torch.tensor([0.1, 0.5, 3.0, -1.0, 0.2, -0.8, 1.5])
    forces = torch.zeros(22)
    forces[8] = f_meas
    state = _state(q0, forces)
    rollout = KinematicRollout(robot32).rollout(state, torch.zeros(3, 8, 7))
    cfg = KinematicCostConfig()
    active = KinematicCost(robot32, cfg).terms(rollout, state)["active"]
    expected = torch.full((3, 8), (f_meas - cfg.f_safe) ** 2)
    torch.testing.assert_close(active, expected, rtol=1e-5, atol=1e-3)
    assert cfg.k_spr * 0.05 < cfg.f_safe  # the bound this replaces was below F_safe
    with pytest.raises(ValueError, match="must exceed f_safe"):
        KinematicCostConfig(f_max=10.0)


def test_infeasible_steps_are_penalised_x1000(robot32):
    """App. E: a step outside the hard joint limits, or in predicted self-collision, has its
    c_lim / c_coll multiplied by 1000; feasible steps keep the soft terms."""
    q_max = robot32.q_max.float()
    q = torch.zeros(2, 3, 7)
    q[:, :, 1] = q_max[1] - 0.01  # inside the soft margin, below the hard limit
    q[1, 2, 1] = q_max[1] + 0.01  # particle 1, step 2: past the hard limit
    rollout = TensorDict(
        {
            R_Q: q,
            "qd": torch.zeros(2, 3, 7),
            "dq": torch.zeros(2, 3, 7),
            R_CONTACT_JN: torch.zeros(2, 3, 0, 7),
        },
        batch_size=[2, 3],
    )
    state = _state(torch.zeros(7))

    def coll(qq):  # a self-collision cost that is 0.05 (> 0.02: colliding) on particle 0, step 0
        c = torch.zeros(qq.shape[:-1])
        c[0, 0] = 0.05
        c[1, 0] = 0.01
        return c

    soft = joint_limit_cost(q, robot32.q_min.float(), q_max)
    plain = KinematicCost(robot32, KinematicCostConfig(infeasible_factor=1.0), coll).terms(
        rollout, state
    )
    cost = KinematicCost(robot32, KinematicCostConfig(), coll).terms(rollout, state)
    torch.testing.assert_close(plain["lim"], 1000.0 * soft)
    factor = torch.ones(2, 3)
    factor[1, 2] = 1000.0
    torch.testing.assert_close(cost["lim"], 1000.0 * soft * factor)
    assert cost["lim"][1, 2] > 1000 * cost["lim"][1, 1]
    torch.testing.assert_close(cost["coll"][0, 0], torch.tensor(1000.0 * 1000.0 * 0.05))
    torch.testing.assert_close(cost["coll"][1, 0], torch.tensor(1000.0 * 0.01))
    torch.testing.assert_close(plain["coll"][0, 0], torch.tensor(1000.0 * 0.05))


def test_kinematic_rollout(robot32):
    q0 = torch.tensor([0.1, 0.5, 3.0, -1.0, 0.2, -0.8, 1.5])
    forces = torch.zeros(22)
    forces[[3, 8]] = 5.0
    model = KinematicRollout(robot32, dt=0.025)
    u = torch.randn(6, 5, 7) * 0.3
    r = model.rollout(_state(q0, forces), u)
    assert r.batch_size == (6, 5)
    q = r.get(R_Q)
    assert torch.allclose(q[:, 0], q0 + 0.025 * u[:, 0], atol=1e-6)
    assert torch.allclose(q[:, -1], q0 + 0.025 * u.sum(1), atol=1e-5)
    p, _ = robot32.ee_pose(q)
    assert torch.allclose(r.get(R_EE_POS), p, atol=1e-5)
    # normal Jacobians: frozen normals at t, Jacobians at the predicted configurations
    _, n_out = robot32.taxel_poses(q0, [3, 8])
    ref = robot32.normal_jacobians(q, [3, 8], normals=-n_out)
    assert torch.allclose(r.get(R_CONTACT_JN), ref, atol=1e-5)
    no_contact = model.rollout(_state(q0), u)
    assert no_contact.get(R_CONTACT_JN).shape == (6, 5, 0, 7)


def _reach_problem(robot32, use_shaping=True):
    q0 = torch.tensor([0.0, 0.3, 3.1, -1.6, 0.0, -0.9, 1.6])
    q_goal = q0 + torch.tensor([0.3, 0.3, 0.0, 0.4, 0.2, -0.2, 0.1])
    p, R = robot32.ee_pose(q_goal)
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.double().numpy().reshape(-1))
    cfg = MPPIConfig()
    cfg.shaping.use_shaping = use_shaping
    mppi = MPPI(robot32, KinematicRollout(robot32), KinematicCost(robot32), cfg)
    return mppi, _state(q0, goal_pos=p, goal_quat=quat), p


def test_mppi_reduces_cost_and_mean_shifts(robot32):
    mppi, state, goal = _reach_problem(robot32)
    # repeated plan() on one state at rest: the cross-replan smoothing term would charge every
    # plan its acceleration from zero velocity; this checks the optimisation of the task cost
    mppi.cfg.w_smooth = 0.0
    first = None
    for i in range(15):
        mppi.plan(state)
        first = mppi.stats["cost_min"] if first is None else first
        if i == 5:
            mu_before = mppi.mu.clone()
            mppi.shift(1)
            assert torch.equal(mppi.mu[:-1], mu_before[1:])
            assert torch.equal(mppi.mu[-1], mu_before[-1])
    assert mppi.stats["cost_min"] < 0.7 * first


def test_closed_loop_reaches_in_free_space(robot32):
    """Receding horizon on the kinematic model itself: the EE converges to the goal."""
    mppi, state, goal = _reach_problem(robot32)
    q = state.get(keys.Q).clone()
    for _ in range(120):
        state.set(keys.Q, q)
        u = mppi.step(state)[0]
        assert (u.abs() <= robot32.qd_max + 1e-6).all()
        q = q + 0.025 * u
    p, _ = robot32.ee_pose(q)
    assert (p - goal).norm() < 0.03


def test_cross_replan_smoothing_cost_and_its_effect_on_jerk(robot32):
    """lambda_acc ||(u_0 - u_prev) / dt||^2 against the last executed action (the measured
    joint velocity before the first step), and less jerk in closed loop than without it."""
    mppi, state, goal = _reach_problem(robot32)
    u0 = torch.tensor([[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -0.2], [0.0] * 7])
    qd = torch.full((7,), 0.05)
    state.set(keys.QD, qd)
    expected = mppi.cfg.w_smooth * ((u0 - qd) / mppi.cfg.dt).square().sum(-1)
    torch.testing.assert_close(mppi.smoothing_cost(u0, state), expected)
    executed = mppi.step(state)[0]
    torch.testing.assert_close(mppi.u_prev, executed)
    expected = mppi.cfg.w_smooth * ((u0 - executed) / mppi.cfg.dt).square().sum(-1)
    torch.testing.assert_close(mppi.smoothing_cost(u0, state), expected)
    mppi.reset()
    assert mppi.u_prev is None

    from tactic.eval.metrics import mean_jerk

    jerk, dist = {}, {}
    for w in (0.0, MPPIConfig().w_smooth):
        mppi, state, goal = _reach_problem(robot32)
        mppi.cfg.w_smooth = w
        q, actions = state.get(keys.Q).clone(), []
        for _ in range(60):
            state.set(keys.Q, q)
            actions.append(mppi.step(state)[0])
            q = q + 0.025 * actions[-1]
        jerk[w] = mean_jerk(torch.stack(actions).numpy(), 0.025)
        dist[w] = float((robot32.ee_pose(q)[0] - goal).norm())
    assert MPPIConfig().w_smooth > 0  # on by default
    assert jerk[MPPIConfig().w_smooth] < 0.8 * jerk[0.0]  # measured: 25.6 vs 40.3 rad/s^3
    assert max(dist.values()) < 0.02  # both still reach (m)


def _with_bad_q(state, joint: int, value: float):
    """A copy of ``state`` whose joint ``joint`` is ``value`` (NaN or inf)."""
    bad = state.clone()
    q = bad.get(keys.Q).clone()
    q[joint] = value
    bad.set(keys.Q, q)
    return bad


def test_rejects_nan_inputs(robot32):
    mppi, state, _ = _reach_problem(robot32)
    bad = state.clone()
    bad.set(keys.TACTILE, torch.full((22,), float("nan")))
    with pytest.raises(ValueError, match="NaN or inf"):
        mppi.step(bad)
    with pytest.raises(ValueError, match="NaN or inf"):
        mppi.step(_with_bad_q(state, 2, float("inf")))


def test_non_finite_costs_raise_and_leave_the_planner_unchanged(robot32):
    mppi, state, _ = _reach_problem(robot32)
    mppi.plan(state)
    mu, cov = mppi.mu.clone(), mppi.cov.clone()

    def bad_cost(rollout, st):
        c = KinematicCost(robot32)(rollout, st)
        c[3, 2] = float("nan")
        return c

    best, qp = mppi.best.clone(), mppi._qp
    mppi.cost = bad_cost
    with pytest.raises(FloatingPointError, match="1 rollouts have non-finite cost"):
        mppi.plan(state)
    assert torch.equal(mppi.mu, mu) and torch.equal(mppi.cov, cov)
    assert torch.equal(mppi.best, best) and mppi._qp is qp


def test_actions_stay_inside_velocity_limits(robot32):
    cfg = MPPIConfig(init_std=200.0)  # absurd noise: everything must still be clipped
    mppi, state, _ = _reach_problem(robot32)
    mppi.cfg = cfg
    mppi.reset()
    forces = torch.zeros(22)
    forces[[2, 9]] = 30.0  # contacts above F_safe: shaping and QP active
    state.set(keys.TACTILE, forces)
    for _ in range(5):
        u, _ = mppi.sample(state)
        assert (u.abs() <= robot32.qd_max + 1e-6).all()
        a = mppi.step(state)
        assert (a.abs() <= robot32.qd_max + 1e-6).all()
    assert mppi.stats["n_violating"] == 2


def test_registry_and_module():
    assert {"tactic-k", "tactic-k-nocasa", "tactic-k-noqp"} <= set(CONTROLLERS)
    with pytest.raises(KeyError, match="known controllers"):
        make_controller("tactic-x")
    ctrl = make_controller("tactic-k-nocasa")
    assert isinstance(ctrl, PlannerModule)
    assert not ctrl.mppi.cfg.shaping.use_shaping and not ctrl.mppi.cfg.shaping.use_qp
    assert make_controller("tactic-k").mppi.cfg.shaping.use_qp


def test_planner_module_in_a_torchrl_rollout():
    from tactic.envs import make

    env = make("maze", seed=1, images=False, max_steps=6)
    ctrl = make_controller("tactic-k", task=env.task, mppi=MPPIConfig(n_particles=32))
    ctrl.reset()
    td = env.rollout(6, policy=ctrl, break_when_any_done=False)
    assert td.batch_size == (6,)
    a = td.get(keys.ACTION)
    assert torch.isfinite(a).all() and (a.abs() <= env.robot.qd_max.float() + 1e-6).all()
    assert td.get(keys.nxt(keys.TRUNCATED))[-1].item()
    env.close()


def test_every_particle_and_the_executed_action_respect_the_safety_cone(robot32):
    mppi, state, _ = _reach_problem(robot32)
    forces = torch.zeros(22)
    forces[[2, 9, 14]] = torch.tensor([30.0, 18.0, 5.0])  # two above F_safe, one active
    state.set(keys.TACTILE, forces)
    A = robot32.normal_jacobians(state.get(keys.Q))[[2, 9]]
    for _ in range(6):
        u, info = mppi.sample(state)
        assert info["n_violating"] == 2
        assert ((u @ A.T) >= -1e-4).all()  # particles, special ones included
        a = mppi.step(state)
        assert ((a @ A.T) >= -1e-4).all()  # the executed action


def test_sample_equals_the_composition_of_its_stages(robot32):
    """Folding S into the noise factor on the host gives the documented pipeline:
    noise -> shape_perturbations -> special particles -> clip -> safety QP -> scaling."""
    from tactic.planners.shaping import safety_projection, shape_perturbations

    mppi, state, _ = _reach_problem(robot32)
    forces = torch.zeros(22)
    forces[[2, 9, 14]] = torch.tensor([30.0, 18.0, 5.0])
    state.set(keys.TACTILE, forces)
    gen = torch.Generator().manual_seed(5)
    mppi.mu = 0.2 * torch.randn(mppi.cfg.horizon, 7, generator=gen)
    mppi.best = 0.3 * torch.randn(mppi.cfg.horizon, 7, generator=gen)
    a = torch.randn(7, 7, generator=gen)
    mppi.cov = a @ a.T + 0.5 * torch.eye(7)
    u, info = mppi.sample(state)
    assert info["n_active"] == 3 and info["n_violating"] == 2

    prepared = mppi.prepare(state)
    jn = prepared.get(keys.PLAN_CONTACT_JN).double()
    f = prepared.get(keys.PLAN_CONTACT_FORCE).double()
    mu = mppi.mu.double()
    sh = mppi.cfg.shaping
    delta = mppi.noise.sample(torch.linalg.cholesky(mppi.cov.double()))
    shaped = shape_perturbations(delta, mu, jn, f, replace(sh, use_qp=False)).delta
    ref = mu + shaped
    ref[0], ref[1] = mu, mppi.best.double()
    qd = robot32.qd_max.double()
    ref = torch.clamp(ref, -qd, qd)
    ref, _ = safety_projection(ref, torch.zeros(7, dtype=torch.float64), jn[f >= sh.f_safe])
    ref = ref * (qd / ref.abs()).amin(-1, keepdim=True).clamp(max=1.0)
    torch.testing.assert_close(u.double(), ref, atol=1e-4, rtol=1e-5)  # float32 QP


def test_prepared_states_are_validated_and_keep_their_contacts(robot32):
    """A state from prepare() plans like the raw one; its inputs are still checked, and
    one without the force entry (older planners wrote none) falls back to the taxels."""
    mppi, state, _ = _reach_problem(robot32)
    forces = torch.zeros(22)
    forces[[2, 9]] = torch.tensor([30.0, 5.0])
    state.set(keys.TACTILE, forces)
    prepared = mppi.prepare(state)
    assert prepared is not state and keys.PLAN not in state.keys()
    torch.testing.assert_close(prepared.get(keys.PLAN_CONTACT_FORCE), torch.tensor([30.0, 5.0]))
    u_raw, _ = mppi.sample(state)
    u_prep, _ = mppi.sample(prepared)
    torch.testing.assert_close(u_prep, u_raw, atol=1e-5, rtol=0)
    older = prepared.clone()
    del older[keys.PLAN_CONTACT_FORCE]
    torch.testing.assert_close(mppi.sample(older)[0], u_prep)
    with pytest.raises(ValueError, match="NaN or inf"):
        mppi.plan(_with_bad_q(prepared, 0, float("nan")))


def test_cost_follows_the_planners_contacts(robot32):
    """With the planner's contacts in the state the spring cost uses their forces; without,
    it selects the same taxels by its own f_min."""
    mppi, state, _ = _reach_problem(robot32)
    forces = torch.zeros(22)
    forces[[3, 8]] = torch.tensor([40.0, 12.0])
    state.set(keys.TACTILE, forces)
    prepared = mppi.prepare(state)
    u = 0.3 * torch.randn(6, 5, 7, generator=torch.Generator().manual_seed(2))
    rollout = mppi.model.rollout(prepared, u)
    cost = KinematicCost(robot32)  # 40 N is represented (f_max = 100 N)
    with_plan = cost.terms(rollout, prepared)["active"]
    without = cost.terms(rollout, state)["active"]
    torch.testing.assert_close(with_plan, without)
    assert bool((with_plan > 0).any())


def test_planning_leaves_ordinary_tensors_and_differentiable_kinematics():
    """plan() runs under inference_mode, but nothing it leaves behind is an inference tensor:
    the planner's state can be modified in place and the robot's FK caches (first built
    inside the planner) still carry gradients."""
    from tactic.robots import load_robot

    robot = load_robot("kinova3").float()  # fresh: its caches are built inside plan()
    mppi, state, _ = _reach_problem(robot)
    forces = torch.zeros(22)
    forces[[2, 9]] = 30.0
    state.set(keys.TACTILE, forces)
    mu = mppi.plan(state)
    assert not any(t.is_inference() for t in (mu, mppi.mu, mppi.cov, mppi.best))
    mppi.mu[0] += 0.1  # in place, outside inference mode
    a = mppi.step(state)
    assert not a.is_inference() and torch.isfinite(a).all()
    q = state.get(keys.Q).clone().requires_grad_(True)
    p, _ = robot.ee_pose(q)
    p.sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


@pytest.mark.parametrize("h", [0.0, 1.0])
def test_contact_hysteresis_holds_contacts_near_the_thresholds(robot32, h):
    """A contact hovering just below f_min / F_safe after being above stays in its set
    with a hysteresis of h N, and drops out without one (or once below the band)."""
    mppi, state, _ = _reach_problem(robot32)
    mppi.cfg.contact_hysteresis = h

    def step(f_a: float, f_b: float) -> tuple[int, int]:
        forces = torch.zeros(22)
        forces[3], forces[9] = f_a, f_b  # taxel 3 near f_min = 2 N, taxel 9 near F_safe = 15 N
        state.set(keys.TACTILE, forces)
        mppi.plan(state)
        return mppi.stats.get("n_active", 0), mppi.stats.get("n_violating", 0)

    assert step(3.0, 16.0) == (2, 1)  # both active, taxel 9 in the QP
    if h:
        assert step(1.5, 14.5) == (2, 1)  # within the band: held
        assert step(0.5, 13.0) == (1, 0)  # below the band: released
    else:
        assert step(1.5, 14.5) == (1, 0)  # no hysteresis: taxel 3 out, taxel 9 out of the QP


def test_accel_limit_bounds_the_executed_change(robot32):
    mppi, state, _ = _reach_problem(robot32)
    mppi.cfg.accel_limit = 1.0  # rad/s^2: at most 0.025 rad/s per 25 ms step
    prev = state.get(keys.QD).clone()
    for _ in range(5):
        a = mppi.step(state)[0]
        assert (a - prev).abs().max() <= 1.0 * mppi.cfg.dt + 1e-6
        prev = a
    mppi.reset()
    mppi.cfg.accel_limit = 0.0
    assert (mppi.step(state)[0] - state.get(keys.QD)).abs().max() > 0.05  # unlimited: larger
