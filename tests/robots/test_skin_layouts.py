"""Named skin layouts: loading, geometry, coverage of the collision hulls, regeneration."""

import json
import runpy
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial import ConvexHull

from tactic.envs.scene import compile_arm_scene
from tactic.envs.skin import Skin, SkinConfig
from tactic.robots import SKIN_LAYOUTS, load_layout, load_robot
from tactic.robots.assets import DATA_DIR

ROOT = Path(__file__).resolve().parents[2]
LAYOUTS = sorted(SKIN_LAYOUTS["kinova3"])


@pytest.fixture(scope="module")
def sim_robot():
    return load_robot("kinova3", skin="sim")


def test_default_and_named_layouts(robot, sim_robot):
    assert robot.layout.name == "kinova-22" and robot.n_taxels == 22
    assert sim_robot.layout.name == "sim" and sim_robot.n_taxels > 100
    assert load_layout("kinova3", "kinova-22").positions.equal(robot.layout.positions)
    with pytest.raises(KeyError, match="known skins: \\['kinova-22', 'sim'\\]"):
        load_robot("kinova3", skin="nope")


@pytest.mark.parametrize("name", LAYOUTS)
def test_layout_geometry(name):
    lay = load_layout("kinova3", name)
    robot = load_robot("kinova3", skin=name)
    assert lay.pad_size == (0.0508, 0.0508)  # the hardware's FlexiForce A502 pad
    links = [robot.link_names.index(link) for link in lay.links]
    assert links == sorted(links)  # ordered from the base to the hand
    assert torch.allclose(lay.normals.norm(dim=-1), torch.ones(lay.n, dtype=torch.float64))
    t1, t2 = lay.tangents()
    assert torch.isfinite(t1).all() and torch.isfinite(t2).all()
    assert (t1 * lay.normals).sum(-1).abs().max() < 1e-12
    assert (t2 * lay.normals).sum(-1).abs().max() < 1e-12


def test_sim_layout_covers_every_moving_link(sim_robot):
    assert set(sim_robot.layout.links) == set(sim_robot.link_names)
    spec = json.loads((DATA_DIR / SKIN_LAYOUTS["kinova3"]["sim"]).read_text())
    assert spec["name"] == "sim" and spec["generator"]["coverage_target"] == 0.97
    assert all(c["covered"] >= 0.95 for c in spec["coverage"].values())


def _hull_surface(model, body, n=2000, seed=0):
    """``n`` area-uniform random points (n, 3) on the body's collision hull, body frame."""
    g = next(
        g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_group[g] == 0
    )
    m = model.geom_dataid[g]
    v = model.mesh_vert[model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[g])
    hull = ConvexHull(v @ R.reshape(3, 3).T + model.geom_pos[g])
    a, b, c = hull.points[hull.simplices].transpose(1, 0, 2)  # (F, 3) corners
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    f = rng.choice(len(area), n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.uniform(size=(n, 1))), rng.uniform(size=(n, 1))
    return (1 - r1) * a[f] + r1 * (1 - r2) * b[f] + r1 * r2 * c[f]


@pytest.mark.parametrize("name,lo,hi", [("sim", 0.9, 1.0), ("kinova-22", 0.0, 0.6)])
def test_skin_attributes_the_hull_surface(name, lo, hi):
    """Area-weighted share of the hull surface the Skin attributes to a pad, per link."""
    robot = load_robot("kinova3", skin=name)
    model, data, ix = compile_arm_scene(robot)
    mujoco.mj_forward(model, data)
    skin = Skin(model, robot, ix.robot_bodies, SkinConfig())
    shares = {}
    for link in robot.link_names:
        b = model.body(link).id
        R, p = data.xmat[b].reshape(3, 3), data.xpos[b]
        hit = [skin.attribute(b, p + R @ x, data) >= 0 for x in _hull_surface(model, b)]
        shares[link] = float(np.mean(hit))
    assert all(lo <= s <= hi for s in shares.values()), shares


def test_generator_reproduces_the_hardware_layout(tmp_path):
    out = tmp_path / "layout.json"
    generator = runpy.run_path(str(ROOT / "scripts" / "make_taxel_layout.py"))
    generator["main"](["--layout", "kinova-22", "--out", str(out)])
    assert out.read_bytes() == (DATA_DIR / "kinova3_taxels.json").read_bytes()


@pytest.mark.slow
def test_generator_reproduces_the_sim_layout(tmp_path):
    out = tmp_path / "layout.json"
    script = ROOT / "scripts" / "make_taxel_layout.py"
    subprocess.run([sys.executable, script, "--layout", "sim", "--out", out], check=True)
    assert out.read_bytes() == (DATA_DIR / "kinova3_sim_taxels.json").read_bytes()
