"""The Panda (``load_robot("panda")``): limits from its MJCF, kinematics against MuJoCo, skin."""

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from tactic.envs.scene import TAXEL_PREFIX, compile_arm_scene
from tactic.envs.skin import Skin, SkinConfig
from tactic.robots import SKIN_LAYOUTS, load_robot
from tactic.robots.assets import DATA_DIR, panda_xml_path

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def panda_scene(panda):
    return compile_arm_scene(panda)


def _random_q(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.q_min.numpy(), robot.q_max.numpy(), (n, robot.n_dof))


def _dofs(model, robot):
    return [model.jnt_dofadr[model.joint(n).id] for n in robot.joint_names]


def test_limits_and_constants_come_from_the_mjcf_and_the_datasheet(panda):
    # robosuite's file itself, read as XML (an independent parse)
    joints = {j.get("name"): j for j in ET.parse(panda_xml_path()).iter("joint")}
    assert panda.joint_names == tuple(f"joint{i}" for i in range(1, 8)) == tuple(joints)
    assert all(j.get("limited") == "true" for j in joints.values())
    ranges = np.array([[float(x) for x in joints[n].get("range").split()] for n in joints])
    np.testing.assert_array_equal(panda.q_min.numpy(), ranges[:, 0])
    np.testing.assert_array_equal(panda.q_max.numpy(), ranges[:, 1])
    # Franka's datasheet speed limits (the MJCF has none)
    np.testing.assert_allclose(panda.qd_max.numpy(), [2.175] * 4 + [2.61] * 3)
    lo, hi = panda.q_min.numpy(), panda.q_max.numpy()
    assert np.all((lo <= panda.q_home) & (panda.q_home <= hi))
    assert panda.ee_link == "right_hand" and panda.link_names[-1] == "link7"
    assert panda.layout.name == "sim" and panda.n_taxels == 291


def test_scene_torque_limits_and_no_link_link_contacts(panda, panda_scene):
    model, _, ix = panda_scene
    np.testing.assert_array_equal(model.actuator_ctrlrange[ix.actuators, 1], [80] * 5 + [12] * 2)
    arm = np.isin(model.geom_bodyid, ix.robot_bodies)
    assert (model.geom_conaffinity[arm] == 0).all()  # links never collide with each other


def test_kinematics_against_mujoco(panda, panda_scene):
    """Link frames, EE pose and Jacobian (mj_jacBody), taxel poses (sites) and taxel
    Jacobians (mj_jac) at random configurations, float64, to 1e-6."""
    model, data, ix = panda_scene
    qs = _random_q(panda, 20)
    q = torch.tensor(qs)
    R_links, o_links = panda.link_frames(q)
    pe, Re = panda.ee_pose(q)
    Je = panda.ee_jacobian(q)
    P, N, J = panda.taxel_kinematics(q)
    dofs = _dofs(model, panda)
    sites = [model.site(f"{TAXEL_PREFIX}{k}").id for k in range(panda.n_taxels)]
    for i, qi in enumerate(qs):
        data.qpos[:] = 0
        data.qpos[ix.robot_qpos] = qi
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for j, link in enumerate(panda.link_names):
            b = model.body(link).id
            np.testing.assert_allclose(o_links[i, j].numpy(), data.xpos[b], atol=1e-6)
            np.testing.assert_allclose(R_links[i, j].numpy().ravel(), data.xmat[b], atol=1e-6)
        b = ix.ee_body
        np.testing.assert_allclose(pe[i].numpy(), data.xpos[b], atol=1e-6)
        np.testing.assert_allclose(Re[i].numpy().ravel(), data.xmat[b], atol=1e-6)
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacBody(model, data, jp, jr, b)
        J_mj = np.vstack([jp[:, dofs], jr[:, dofs]])
        np.testing.assert_allclose(Je[i].numpy(), J_mj, atol=1e-6)
        np.testing.assert_allclose(P[i].numpy(), data.site_xpos[sites], atol=1e-6)
        # a pad site's z axis is the pad's outward normal
        np.testing.assert_allclose(N[i].numpy(), data.site_xmat[sites][:, [2, 5, 8]], atol=1e-6)
        for k in range(0, panda.n_taxels, 7):  # every 7th pad: all links, fast
            jac = np.zeros((3, model.nv))
            mujoco.mj_jac(model, data, jac, None, P[i, k].numpy(), model.site_bodyid[sites[k]])
            np.testing.assert_allclose(J[i, k].numpy(), jac[:, dofs], atol=1e-6)


def test_batched_float32_and_planning_paths_agree(panda):
    q = torch.tensor(_random_q(panda, 24, seed=3)).reshape(4, 6, 7)
    idx = torch.tensor([0, 60, 150, 290])
    J = panda.taxel_jacobians(q, idx)
    assert J.shape == (4, 6, 4, 3, 7)
    p32 = load_robot("panda").float()
    torch.testing.assert_close(p32.taxel_jacobians(q.float(), idx).double(), J, atol=1e-5, rtol=0)
    _, n_out = panda.taxel_poses(q, idx)
    p, R, jn = panda.planning_kinematics(q, idx)
    torch.testing.assert_close(jn, (-n_out[..., None, :] @ J)[..., 0, :], atol=1e-12, rtol=0)
    torch.testing.assert_close((p, R), panda.ee_pose(q))
    n_c, rows = panda.contact_rows_numpy(q[0, 0].numpy(), idx.numpy())
    np.testing.assert_allclose(rows, jn[0, 0].numpy(), atol=1e-12)
    np.testing.assert_allclose(n_c, -n_out[0, 0].numpy(), atol=1e-12)


def test_sim_layout_tiles_every_moving_link(panda, panda_scene):
    lay = panda.layout
    assert SKIN_LAYOUTS["panda"] == {"sim": "panda_sim_taxels.json"}
    assert set(lay.links) == set(panda.link_names)
    links = [panda.link_names.index(link) for link in lay.links]
    assert links == sorted(links)  # ordered from the base to the hand
    t1, t2 = lay.tangents()
    assert torch.isfinite(t1).all() and (t1 * lay.normals).sum(-1).abs().max() < 1e-12
    spec = json.loads((DATA_DIR / "panda_sim_taxels.json").read_text())
    assert spec["robot"] == "panda" and spec["generator"]["coverage_target"] == 0.97
    assert all(c["covered"] >= 0.95 for c in spec["coverage"].values())
    # a contact on a pad centre, pushed in by 5 mm, is attributed to a pad of its link
    model, data, ix = panda_scene
    data.qpos[:] = 0
    mujoco.mj_forward(model, data)
    skin = Skin(model, panda, ix.robot_bodies, SkinConfig())
    P, N = panda.taxel_poses(torch.zeros(7, dtype=torch.float64))
    for k in range(0, panda.n_taxels, 11):
        b = model.body(lay.links[k]).id
        pad = skin.attribute(b, P[k].numpy() - 0.005 * N[k].numpy(), data)
        assert pad >= 0 and lay.links[pad] == lay.links[k]


def test_the_shipped_self_collision_model_of_the_panda(panda):
    """The TACTIC-K cost term of the Panda: its own checkpoint, against MuJoCo's labels."""
    from tactic.models.self_collision import self_collision_labels
    from tactic.planners.collision import load_self_collision

    net = load_self_collision(robot="panda")
    info = net.checkpoint_info
    assert info["robot"] == "panda" and net.config.n_joints == 7
    assert info["metrics"]["val"]["accuracy"] > 0.98
    q = _random_q(panda, 200, seed=11)
    true = self_collision_labels(panda, q)
    with torch.no_grad():
        pred = net(torch.as_tensor(q, dtype=torch.float32)).double().numpy()
    assert np.mean((pred < 0) == (true < 0)) > 0.95
    q_home = torch.tensor(panda.q_home, dtype=torch.float32)
    assert net(q_home).item() > 0  # the rest posture is free


@pytest.mark.slow
def test_generator_reproduces_the_panda_layout(tmp_path):
    out = tmp_path / "layout.json"
    script = ROOT / "scripts" / "make_taxel_layout.py"
    subprocess.run([sys.executable, script, "--robot", "panda", "--out", out], check=True)
    assert out.read_bytes() == (DATA_DIR / "panda_sim_taxels.json").read_bytes()
