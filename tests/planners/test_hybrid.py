"""Hybrid rollouts, c_pred, two-fidelity re-scoring, the draft safeguard, the value term."""

import pytest
import torch
from tensordict import TensorDict

from tactic import keys
from tactic.models import DraftWorldModel, WorldModel
from tactic.models.testing import synthetic_batch
from tactic.models.value import GoalConditionedIQL
from tactic.planners.costs import KinematicCost
from tactic.planners.hybrid import (
    R_CONTACT_P,
    R_LATENT,
    HybridConfig,
    HybridCost,
    HybridRollout,
    contact_onsets,
    predicted_force_cost,
    value_terminal,
)
from tactic.planners.mppi import MPPI, MPPIConfig
from tactic.planners.rollout import KinematicRollout

IMG = 16


@pytest.fixture(scope="module")
def robot32():
    from tactic.robots import load_robot

    return load_robot("kinova3").float()


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    hp = dict(WorldModel.TINY, image_size=IMG)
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
        robot32, prob, q0.expand(N, H, 7), q0.expand(N, H, 7), torch.zeros(N, H, 7), 226.5, 15.0
    )
    assert torch.equal(zero, torch.zeros(N, H))
    # taxel 8 in contact from step 0; move it into its contact (against the separation row)
    prob[:, :, 8] = 0.9
    jn = robot32.normal_jacobians(q0, [8])[0]  # separation direction
    into = -jn / jn.norm() * 0.02  # joint step per control step
    dq = torch.stack([into * 1.0, into * 2.0])[:, None].expand(N, H, 7)  # slow, fast
    q = q0 + torch.cumsum(dq, 1)
    c = predicted_force_cost(robot32, prob, q, q, dq, 2000.0, 1.0)
    assert (c[:, 0] == 0).all()  # nothing accumulates at the onset step itself
    assert (c[:, -1] > c[:, 1]).all()  # grows with compression over the horizon
    assert c[1, -1] > c[0, -1]  # and with faster motion into the contact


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
    from tactic.planners.costs import discounted_sum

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
    # the re-scored costs are exactly the full model's
    full = HybridRollout(robot32, world, None, cfg)
    full.z_hist, full.a_hist, full.z_goal = hyb.z_hist, hyb.a_hist, hyb.z_goal
    assert torch.allclose(J2[top], total(full.rollout(state, u[top])), atol=1e-4)


def test_draft_fallback_triggers_and_expires(robot32, models):
    world, draft = models
    cfg = HybridConfig(tau_draft=0.1, t_full=4)
    hyb = HybridRollout(robot32, world, draft, cfg)
    hyb.observe(_obs(0))
    state = _state()
    u = torch.zeros(5, 8, 7)
    hyb.rollout(state, u)
    assert hyb.using_draft
    hyb.observe(_obs(7))  # a very different observation: large one-step draft error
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
