"""Hybrid rollouts, c_pred, two-fidelity re-scoring, the draft safeguard, the value term."""

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.models import DraftWorldModel, WorldModel
from tactic.models.value import GoalConditionedIQL
from tactic.planners.costs import KinematicCost, discounted_sum
from tactic.planners.hybrid import (
    R_CONTACT_P,
    R_LATENT,
    R_Q_DEC,
    HybridConfig,
    HybridCost,
    HybridRollout,
    contact_onsets,
    predicted_force_cost,
    value_terminal,
)
from tactic.planners.mppi import MPPI, MPPIConfig, mppi_weights
from tactic.planners.rollout import KinematicRollout
from tactic.testing.models import synthetic_batch

IMG = 16


@pytest.fixture(scope="module")
def robot32():
    from tactic.robots import load_robot

    return load_robot("kinova3").float()


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    hp = dict(WorldModel.TINY, image_size=IMG, n_dof=7, n_taxels=22)
    draft = DraftWorldModel(teacher_hparams=hp, hidden=32).eval()
    with torch.no_grad():  # untrained models start near identity: make them differ
        for p in list(draft.draft.parameters()) + list(draft.full.predictor.parameters()):
            p.add_(0.2 * torch.randn_like(p))
    return draft.full, draft


def _obs(seed=0):
    b = synthetic_batch(1, 1, image_size=IMG, seed=seed)
    return b[0, 0].select(keys.OBS)


def _state(q=None, forces=None):
    q = torch.tensor([0.0, 0.6, 3.1, -1.1, 0.0, -1.0, 1.6]) if q is None else q
    return TensorDict(
        {
            keys.OBS: {
                "q": q,
                "qd": torch.zeros(7),
                "tactile": torch.zeros(22) if forces is None else forces,
            }
        },
        batch_size=[],
    )


def test_kinematic_part_equals_fk_alone(robot32, models):
    world, draft = models
    hyb = HybridRollout(robot32, world, draft, HybridConfig())
    hyb.observe(_obs())
    forces = torch.zeros(22)
    forces[[4, 9]] = 6.0
    state = _state(forces=forces)
    u = torch.randn(12, 8, 7) * 0.3
    out = hyb.rollout(state, u)
    ref = KinematicRollout(robot32).rollout(state, u)
    for k in ref.keys():
        assert torch.equal(out.get(k), ref.get(k)), k
    assert out.get(R_LATENT).shape == (12, 8, world.latent_dim)
    assert out.get(R_CONTACT_P).shape == (12, 8, 22)


def test_contact_onsets():
    p = torch.zeros(1, 4, 3)
    p[0, 2, 0] = 0.9
    p[0, 1:, 1] = 0.8
    assert contact_onsets(p).tolist() == [[2, 1, 4]]


def test_c_pred_zero_without_contact_and_grows_with_compression(robot32):
    N, H = 2, 6
    q0 = torch.tensor([0.0, 0.6, 3.1, -1.1, 0.0, -1.0, 1.6])
    prob = torch.zeros(N, H, 22)
    zero = predicted_force_cost(
        robot32, prob, q0.expand(N, H, 7), torch.zeros(N, H, 7), 226.5, 15.0
    )
    assert torch.equal(zero, torch.zeros(N, H))
    # taxel 8 in contact from step 0; move it into its contact (against the separation row)
    prob[:, :, 8] = 0.9
    jn = robot32.normal_jacobians(q0, [8])[0]  # separation direction
    into = -jn / jn.norm() * 0.02  # joint step per control step
    dq = torch.stack([into * 1.0, into * 2.0])[:, None].expand(N, H, 7)  # slow, fast
    q = q0 + torch.cumsum(dq, 1)
    c = predicted_force_cost(robot32, prob, q, dq, 2000.0, 1.0)
    assert (c[:, 0] == 0).all()  # nothing accumulates at the onset step itself
    assert (c[:, -1] > c[:, 1]).all()  # grows with compression over the horizon
    assert c[1, -1] > c[0, -1]  # and with faster motion into the contact


def test_c_pred_reference_is_the_rolled_out_configuration_at_onset(robot32):
    """A predicted onset takes its normal from the rolled-out joints there (F_k), starts at
    f_min's compression and accumulates afterwards; checked against a per-step reference."""
    N, H, k = 3, 8, 8
    q0 = torch.tensor([0.0, 0.6, 3.1, -1.1, 0.0, -1.0, 1.6])
    prob = torch.zeros(N, H, 22)
    prob[:, 2:, k] = 0.9  # decoded contact from step 2 on
    jn0 = robot32.normal_jacobians(q0, [k])[0, 0]
    gen = torch.Generator().manual_seed(0)
    dq = -0.03 * jn0 / jn0.norm() + 0.01 * torch.randn(N, H, 7, generator=gen)
    q = q0 + torch.cumsum(dq, 1)
    k_spr, f_safe, f_min = 300.0, 2.5, 2.0
    c = predicted_force_cost(robot32, prob, q, dq, k_spr, f_safe, f_min=f_min)
    n_ref = -robot32.taxel_poses(q[:, 2], [k])[1]  # (N, 1, 3) at the onset configuration
    jn = robot32.normal_jacobians(q, [k], normals=n_ref[:, None].expand(N, H, 1, 3))[..., 0, :]
    delta, ref = torch.full((N,), f_min / k_spr), torch.zeros(N, H)
    for i in range(3, H):  # the step from the onset configuration on
        delta = (delta - (jn[:, i] * dq[:, i]).sum(-1)).clamp(min=0)
        ref[:, i] = (k_spr * delta - f_safe).clamp(min=0).square() / 22
    assert bool((ref[:, -1] > 0).all())
    torch.testing.assert_close(c, ref, rtol=1e-4, atol=1e-6)


def test_c_pred_starts_from_the_measured_force_and_ignores_decoded_joints(robot32, models):
    """A contact measured at 30 N is 30 N at the start of c_pred's horizon (it started from
    zero compression: holding still against it cost nothing), and the decoded joints
    (~0.2 rad off) no longer set the normals."""
    world, draft = models
    hyb = HybridRollout(robot32, world, None, HybridConfig())
    hyb.observe(_obs())
    forces = torch.zeros(22)
    forces[8] = 30.0
    state = _state(forces=forces)
    r = hyb.rollout(state, torch.zeros(4, 8, 7))  # holding still
    r.set(R_CONTACT_P, torch.zeros(4, 8, 22))  # no predicted onset: only the measured one
    cost = HybridCost(robot32, KinematicCost(robot32))
    pred = cost.terms(r, state)["pred"]
    torch.testing.assert_close(pred, torch.full((4, 8), (30.0 - 15.0) ** 2 / 22))
    u = 0.3 * torch.randn(4, 8, 7, generator=torch.Generator().manual_seed(1))
    r = hyb.rollout(state, u)
    r.set(R_CONTACT_P, (torch.arange(22) % 3 == 0).float().expand(4, 8, 22).clone())
    before = cost.terms(r, state)["pred"]
    r.set(R_Q_DEC, r.get(R_Q_DEC) + 0.2)
    torch.testing.assert_close(cost.terms(r, state)["pred"], before)


def test_two_fidelity_rescores_only_top_m(robot32, models):
    world, draft = models
    cfg = HybridConfig(top_m=4)
    hyb = HybridRollout(robot32, world, draft, cfg)
    hyb.observe(_obs())
    hyb.set_goal(_obs(seed=3))
    state = _state()
    cost = HybridCost(robot32, KinematicCost(robot32), cfg)
    u = torch.randn(20, 8, 7) * 0.3
    r = hyb.rollout(state, u)

    def total(rr):
        return discounted_sum(cost(rr, state), 0.98)

    J = total(r)
    J2 = hyb.rescore(state, u, r, J, total)
    top = torch.topk(J, 4, largest=False).indices
    changed = torch.nonzero(J2 != J).flatten()
    assert set(changed.tolist()) <= set(top.tolist()) and len(changed) > 0
    rest = torch.ones(20, dtype=torch.bool)
    rest[top] = False
    assert torch.equal(J2[rest], J[rest])
    # the re-scored costs are the full model's, shifted by their mean offset to the draft's
    full = HybridRollout(robot32, world, None, cfg)
    full.z_hist, full.a_hist, full.z_goal = hyb.z_hist, hyb.a_hist, hyb.z_goal
    j_full = total(full.rollout(state, u[top]))
    offset = (j_full - J[top]).mean()
    assert torch.allclose(J2[top], j_full - offset, atol=1e-4)
    assert hyb.timings["rescore_offset"] == pytest.approx(float(offset), abs=1e-4)


class _DraftPredictingWorld(torch.nn.Module):
    """The full world model with its predictor replaced by the draft's: full and draft
    rollouts then give identical latents, so any cost difference is one we add."""

    def __init__(self, world, draft):
        super().__init__()
        self.world, self.draft = world, draft
        self.context, self.latent_dim = world.context, world.latent_dim

    def rollout(self, z_ctx, actions, a_ctx=None):
        return self.draft.rollout(z_ctx, actions, a_ctx)

    def encode(self, obs):
        return self.world.encode(obs)

    def decode_contacts(self, z):
        return self.world.decode_contacts(z)

    def decode_q(self, z):
        return self.world.decode_q(z)


def test_two_fidelity_constant_offset_gives_the_draft_weights(robot32, models):
    """full = draft + constant: re-scoring must not move any MPPI weight (the raw full costs
    in one softmax with the draft costs gave the re-scored particles all the weight)."""
    world, draft = models
    cfg = HybridConfig(top_m=5)
    hyb = HybridRollout(robot32, _DraftPredictingWorld(world, draft), draft, cfg)
    hyb.observe(_obs())  # no latent goal: the untrained model's c_goal is ~1e7, float32 noise ~1
    state = _state()
    cost = HybridCost(robot32, KinematicCost(robot32), cfg)
    u = torch.randn(30, 8, 7, generator=torch.Generator().manual_seed(4)) * 0.3
    r = hyb.rollout(state, u)
    J = discounted_sum(cost(r, state), 0.98)
    for const in (-50.0, -3.0, 4.0):
        J2 = hyb.rescore(
            state, u, r, J, lambda rr, c=const: discounted_sum(cost(rr, state), 0.98) + c
        )
        torch.testing.assert_close(mppi_weights(J2, 0.05), mppi_weights(J, 0.05))
        assert hyb.timings["rescore_offset"] == pytest.approx(const, abs=1e-4)


def test_draft_safeguard_checks_the_executed_action(robot32, models):
    """The one-step draft error is that of the action that ran (after the MPPI update and the
    projection), not of the pre-update mean (particle 0)."""
    world, draft = models
    hyb = HybridRollout(robot32, world, draft, HybridConfig())
    hyb.observe(_obs(0))
    z_ctx, a_ctx = hyb.context()
    u = torch.zeros(5, 8, 7)  # particle 0, the pre-update mean, is at rest
    hyb.rollout(_state(), u)
    executed = torch.tensor([0.6, -0.4, 0.5, 0.8, -0.7, 0.3, 0.9])
    with torch.no_grad():
        z1 = world.encode(_obs(1).unsqueeze(0))[0]
        pred = draft.rollout(z_ctx, executed.reshape(1, 1, 7), a_ctx)[0, 0]
        pred_mean = draft.rollout(z_ctx, u[:1, :1], a_ctx)[0, 0]
    expected = float((pred - z1).norm() / z1.norm())
    assert abs(expected - float((pred_mean - z1).norm() / z1.norm())) > 1e-3  # distinguishable
    hyb.observe(_obs(1), executed)
    assert hyb.last_draft_error == pytest.approx(expected, rel=1e-5)


def test_draft_fallback_triggers_and_expires(robot32, models):
    world, draft = models
    cfg = HybridConfig(tau_draft=0.1, t_full=4)
    hyb = HybridRollout(robot32, world, draft, cfg)
    hyb.observe(_obs(0))
    state = _state()
    u = torch.zeros(5, 8, 7)
    hyb.rollout(state, u)
    assert hyb.using_draft
    hyb.observe(_obs(7), u[0, 0])  # a very different observation: large one-step draft error
    assert hyb.last_draft_error > 0.1 and not hyb.using_draft and hyb.fallbacks == 1
    for _ in range(4):  # small errors afterwards: count down T_full steps
        hyb.rollout(state, u)
        hyb._draft_next = torch.stack(hyb.z_hist)[-1].clone()  # pretend a perfect draft
        hyb.observe(_obs(7))
    assert hyb.using_draft and hyb.full_steps_left == 0


def test_value_term_sign_and_mppi_integration(robot32, models):
    world, draft = models
    value = GoalConditionedIQL(latent_dim=world.latent_dim, hidden=16).eval()
    with torch.no_grad():
        value.v[-1].weight.zero_()
        value.v[-1].bias.fill_(2.0)
    hyb = HybridRollout(robot32, world, draft, HybridConfig())
    hyb.observe(_obs())
    hyb.set_goal(_obs(5))
    r = hyb.rollout(_state(), torch.zeros(3, 8, 7))
    assert torch.allclose(value_terminal(value, 0.1)(r, _state()), torch.full((3,), -0.2))
    cost = HybridCost(robot32, KinematicCost(robot32))
    mppi = MPPI(robot32, hyb, cost, MPPIConfig(n_particles=16), terminal=value_terminal(value))
    a = mppi.step(_state())
    assert a.shape == (1, 7) and torch.isfinite(a).all()


def test_compression_scan_matches_the_step_by_step_spring_with_onsets():
    """The reflected-walk scan used by c_active and c_pred against the plain recursion."""
    from tactic.planners.costs import compression

    g = torch.Generator().manual_seed(0)
    N, H, K = 50, 8, 6
    dx = torch.randn(N, H, K, generator=g, dtype=torch.float64) * 0.01
    delta0 = torch.rand(N, K, generator=g, dtype=torch.float64) * 0.05
    onset = torch.randint(0, H + 2, (N, K), generator=g)
    d, ref = delta0.clone(), []
    for i in range(H):
        st = onset <= i
        d = torch.where(st, (d - dx[:, i]).clamp(min=0), d)
        ref.append(torch.where(st, d, 0.0))
    st = onset[:, None, :] <= torch.arange(H)[None, :, None]
    new = torch.where(st, compression(delta0, torch.where(st, dx, 0.0)), 0.0)
    torch.testing.assert_close(new, torch.stack(ref, 1), rtol=0, atol=1e-12)


def test_goal_scale_puts_c_goal_in_the_units_of_the_position_term(robot32, models):
    """With goal_scale alpha, c_goal = w_goal mean_d(z - z_g)^2 / (alpha sigma_p^2): a latent
    distance equal to alpha * d^2 costs what the kinematic term charges for distance d."""
    full, _ = models
    kin = KinematicCost(robot32)
    N, H, d = 3, 4, full.latent_dim
    z = torch.randn(N, H, d)
    zg = torch.randn(d)
    td = TensorDict({R_LATENT: z, "z_goal": zg.expand(N, H, d)}, batch_size=[N, H])
    plain = HybridCost(robot32, kin)
    scaled = HybridCost(robot32, kin, goal_scale=2.5)
    c = (z - zg).square().mean(-1)
    sigma = kin.cfg.sigma_p
    for cost, want in ((plain, 10.0 * c), (scaled, 10.0 * c / (2.5 * sigma**2))):
        out = cost.goal_term(td)
        torch.testing.assert_close(out, want)
    with pytest.raises(ValueError, match="positive"):
        HybridCost(robot32, kin, goal_scale=0.0)
