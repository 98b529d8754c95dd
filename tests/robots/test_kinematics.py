"""Batched kinematics against MuJoCo itself, pytorch-kinematics and finite differences."""

import mujoco
import numpy as np
import pytest
import torch

from tactic.envs.scene import TAXEL_PREFIX
from tactic.robots import load_robot


def _random_q(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.q_min.numpy(), -np.pi)
    hi = np.minimum(robot.q_max.numpy(), np.pi)
    return rng.uniform(lo, hi, (n, robot.n_dof))


def _mj_at(scene, q):
    model, data, ix = scene
    data.qpos[:] = 0
    data.qpos[ix.robot_qpos] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return model, data


def test_layout(robot):
    lay = robot.layout
    assert lay.n == 22
    counts = {g: lay.groups.count(g) for g in dict.fromkeys(lay.groups)}
    assert counts == {"upper_arm": 6, "forearm": 6, "wrist_1": 5, "wrist_2": 5}
    assert lay.pad_size == (0.0508, 0.0508)
    # ordering runs from the base to the hand
    links = [robot.link_names.index(name) for name in lay.links]
    assert links == sorted(links)
    assert torch.allclose(lay.normals.norm(dim=-1), torch.ones(22, dtype=torch.float64))
    t1, t2 = lay.tangents()
    assert (t1 * lay.normals).sum(-1).abs().max() < 1e-12
    assert (t2 * lay.normals).sum(-1).abs().max() < 1e-12


def test_against_mujoco(robot, scene):
    """Taxel positions/normals vs MuJoCo sites, Jacobians vs mj_jac, to 1e-5 (float64)."""
    qs = _random_q(robot, 25)
    P, N, J = robot.taxel_kinematics(torch.tensor(qs))
    pe, Re = robot.ee_pose(torch.tensor(qs))
    Je = robot.ee_jacobian(torch.tensor(qs))
    R_links, o_links = robot.link_frames(torch.tensor(qs))
    for i, q in enumerate(qs):
        model, data = _mj_at(scene, q)
        for j, link in enumerate(robot.link_names):
            b = model.body(link).id
            np.testing.assert_allclose(o_links[i, j].numpy(), data.xpos[b], atol=1e-5)
            np.testing.assert_allclose(R_links[i, j].numpy().ravel(), data.xmat[b], atol=1e-5)
        for k in range(robot.n_taxels):
            s = model.site(f"{TAXEL_PREFIX}{k}").id
            np.testing.assert_allclose(P[i, k].numpy(), data.site_xpos[s], atol=1e-5)
            # the site's z axis is the pad's outward normal
            np.testing.assert_allclose(N[i, k].numpy(), data.site_xmat[s][[2, 5, 8]], atol=1e-5)
            jac = np.zeros((3, model.nv))
            mujoco.mj_jac(model, data, jac, None, P[i, k].numpy(), model.site_bodyid[s])
            np.testing.assert_allclose(J[i, k].numpy(), jac[:, robot_dofs(model, robot)], atol=1e-5)
        b = model.body(robot.ee_link).id
        np.testing.assert_allclose(pe[i].numpy(), data.xpos[b], atol=1e-5)
        np.testing.assert_allclose(Re[i].numpy().ravel(), data.xmat[b], atol=1e-5)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacBody(model, data, jp, jr, b)
        dofs = robot_dofs(model, robot)
        np.testing.assert_allclose(Je[i].numpy(), np.vstack([jp[:, dofs], jr[:, dofs]]), atol=1e-5)


def robot_dofs(model, robot):
    return [model.jnt_dofadr[model.joint(n).id] for n in robot.joint_names]


def test_against_pytorch_kinematics(robot):
    q = torch.tensor(_random_q(robot, 16, seed=1))
    frames = robot.chain.forward_kinematics(q)
    T = robot.link_transforms(q)
    for j, link in enumerate(robot.link_names):
        assert torch.allclose(T[:, j], frames[link].get_matrix().double(), atol=1e-6)
    _, T_ee = robot.forward_kinematics(q)
    assert torch.allclose(T_ee, frames[robot.ee_link].get_matrix().double(), atol=1e-6)


def test_batched_shapes_subsets_and_dtypes(robot):
    q = torch.tensor(_random_q(robot, 30, seed=2)).reshape(5, 6, 7)
    J = robot.taxel_jacobians(q)
    assert J.shape == (5, 6, 22, 3, 7)
    idx = [3, 11, 20]
    assert torch.equal(robot.taxel_jacobians(q, idx), J[..., idx, :, :])
    r32 = load_robot("kinova3").float()
    J32 = r32.taxel_jacobians(q.float())
    assert J32.dtype == torch.float32
    assert torch.allclose(J32.double(), J, atol=1e-5)
    with pytest.raises(TypeError, match="robot.to"):
        r32.taxel_jacobians(q)  # float64 input to a float32 robot
    with pytest.raises(ValueError, match="7 joints"):
        robot.taxel_jacobians(q[..., :6])


def test_single_configuration_equals_the_batched_one(robot):
    """One configuration (n,) gives the batched result without its batch dimension."""
    q = torch.tensor(_random_q(robot, 4, seed=5))
    for qi in q:
        for idx in (None, [0, 7, 21], torch.tensor([12])):
            single = robot.taxel_kinematics(qi, idx)
            batched = robot.taxel_kinematics(qi[None], idx)
            for a, b in zip(single, batched, strict=True):
                assert a.dtype == b.dtype and a.shape == b.shape[1:]
                torch.testing.assert_close(a, b[0], atol=1e-12, rtol=0)
    r32 = load_robot("kinova3").float()
    assert r32.taxel_kinematics(q[0].float())[2].dtype == torch.float32


def test_contact_rows_at_one_configuration_equal_n_transpose_j(robot):
    """The planner's per-step normals and rows (NumPy triple products) against n^T J."""
    q = torch.tensor(_random_q(robot, 3, seed=8))
    idx = np.array([0, 5, 9, 21])
    for qi in q:
        normals, jn = robot.contact_rows_numpy(qi.numpy(), idx)
        _, n_out, J = robot.taxel_kinematics(qi[None], torch.as_tensor(idx))
        np.testing.assert_allclose(normals, -n_out[0].numpy(), atol=1e-12)
        ref = (-n_out[0][:, None, :] @ J[0])[:, 0, :]
        np.testing.assert_allclose(jn, ref.numpy(), atol=1e-12)


def test_planning_kinematics_matches_per_taxel_jacobians(robot):
    """The rollout's normal rows (triple-product form, batch-last FK) against n^T J."""
    q = torch.tensor(_random_q(robot, 24, seed=6)).reshape(4, 6, 7)
    idx = torch.tensor([2, 9, 17])
    p, R = robot.ee_pose(q)
    J = robot.taxel_jacobians(q, idx)  # (4, 6, 3, 3, 7)
    _, n_out = robot.taxel_poses(q, idx)
    frozen = torch.tensor([[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).double()
    per_batch = -n_out  # (4, 6, 3, 3)
    for normals in (None, frozen, per_batch[:, :1]):
        p2, R2, jn = robot.planning_kinematics(q, idx, normals)
        n_c = -n_out if normals is None else normals.expand_as(n_out)
        ref = (n_c[..., None, :] @ J)[..., 0, :]
        torch.testing.assert_close(jn, ref, atol=1e-12, rtol=0)
        torch.testing.assert_close(p2, p)
        torch.testing.assert_close(R2, R)


def test_general_axis_path_equals_the_z_axis_fast_path(robot):
    """Robots whose joints are not all about z take the batch-first general path."""
    import copy

    general = copy.deepcopy(robot)
    general._z_axes = False
    q = torch.tensor(_random_q(robot, 12, seed=7)).reshape(3, 4, 7)
    idx = torch.tensor([1, 8, 19])
    frozen = torch.tensor([[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).double()
    for a, b in zip(robot.link_frames(q), general.link_frames(q), strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    for a, b in zip(robot.taxel_kinematics(q, idx), general.taxel_kinematics(q, idx), strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    for normals in (None, frozen):
        fast = robot.planning_kinematics(q, idx, normals)
        slow = general.planning_kinematics(q, idx, normals)
        for a, b in zip(fast, slow, strict=True):
            torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    # the single-configuration host path too (the general robot goes through torch)
    for a, b in zip(
        robot.contact_rows_numpy(q[0, 0].numpy(), idx.numpy()),
        general.contact_rows_numpy(q[0, 0].numpy(), idx.numpy()),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_taxel_normals_at_their_own_configurations_are_the_diagonal_of_taxel_poses(robot):
    import copy

    q = torch.tensor(_random_q(robot, 2 * robot.n_taxels, seed=3)).reshape(2, robot.n_taxels, 7)
    _, every = robot.taxel_poses(q)  # (2, K, K, 3): every taxel at every configuration
    diagonal = torch.diagonal(every, dim1=1, dim2=2).transpose(1, 2)
    assert torch.equal(robot.taxel_normals_at(q), diagonal)
    idx = torch.tensor([2, 11, 20])
    _, sub = robot.taxel_poses(q[:, idx], idx)
    assert torch.equal(
        robot.taxel_normals_at(q[:, idx], idx), torch.diagonal(sub, dim1=1, dim2=2).transpose(1, 2)
    )
    general = copy.deepcopy(robot)
    general._z_axes = False
    torch.testing.assert_close(general.taxel_normals_at(q), diagonal, atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="one configuration per taxel"):
        robot.taxel_normals_at(q[:, :5])


def test_jacobian_matches_finite_differences(robot):
    q = torch.tensor(_random_q(robot, 4, seed=3))
    J = robot.taxel_jacobians(q)
    h = 1e-6
    for j in range(robot.n_dof):
        dq = torch.zeros(7, dtype=torch.float64)
        dq[j] = h
        p_plus, _ = robot.taxel_poses(q + dq)
        p_minus, _ = robot.taxel_poses(q - dq)
        fd = (p_plus - p_minus) / (2 * h)
        assert torch.allclose(fd, J[..., j], atol=1e-7)


def test_normal_jacobian_sign_convention(robot):
    """``Jn u > 0`` moves the pad against its outward normal: away from a touching object."""
    q = torch.tensor(_random_q(robot, 8, seed=4))
    Jn = robot.normal_jacobians(q)  # (8, 22, 7)
    p0, n_out = robot.taxel_poses(q)
    dt = 1e-6
    for k in (0, 7, 14, 21):
        u = Jn[:, k] / Jn[:, k].norm(dim=-1, keepdim=True)  # separating direction
        p1, _ = robot.taxel_poses(q + dt * u)
        v_out = ((p1[:, k] - p0[:, k]) * n_out[:, k]).sum(-1) / dt
        assert (v_out < 0).all()
        assert torch.allclose(-v_out, (Jn[:, k] * u).sum(-1), atol=1e-5)


def test_limits(robot):
    assert robot.q_min.shape == robot.q_max.shape == robot.qd_max.shape == (7,)
    assert (robot.q_min < robot.q_max).all()
    # datasheet joint ranges of the limited Gen3 joints
    assert robot.q_max[[1, 3, 5]].tolist() == pytest.approx([2.41, 2.66, 2.23])
    assert (robot.qd_max > 1.0).all() and (robot.qd_max < 1.5).all()


def test_unknown_robot():
    with pytest.raises(KeyError, match="known robots"):
        load_robot("nope")
