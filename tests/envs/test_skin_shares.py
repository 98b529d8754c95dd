"""Where contact force goes: Skin.body_force, contact_force_shares, the Maze's skin_layout."""

import numpy as np
import pytest
import torch

from tactic import keys
from tactic.envs import make
from tactic.envs.skin import contact_force_shares
from tactic.robots import load_robot


def test_contact_force_shares_against_sums():
    rng = np.random.default_rng(0)
    f = rng.uniform(0, 5, (4, 6, 3, 2))  # episodes, steps, bodies, (sensed, unsensed)
    f[..., 0, :] = 0.0  # a body that never touches
    s = contact_force_shares(f, ["a", "b", "c"])
    total = f.sum()
    assert s["total_force"] == pytest.approx(total)
    assert s["sensed_fraction"] == pytest.approx(f[..., 0].sum() / total)
    assert set(s["links"]) == {"b", "c"}
    b = f[..., 1, :]
    assert s["links"]["b"]["share"] == pytest.approx(b.sum() / total)
    assert s["links"]["b"]["sensed_fraction"] == pytest.approx(b[..., 0].sum() / b.sum())
    assert np.isnan(contact_force_shares(np.zeros((2, 3, 2)), ["a", "b", "c"])["sensed_fraction"])


def test_maze_with_the_sim_skin_senses_its_contacts():
    env = make("maze", seed=0, images=False, skin_layout="sim")
    assert env.robot.layout.name == "sim"
    n = env.robot.n_taxels
    assert env.observation_spec[keys.OBS][keys.TACTILE[1]].shape == (n,)
    td = env.reset()
    # push the hand toward the poles until something touches
    u = torch.tensor([0.0, 0.8, 0.0, 0.8, 0.0, 0.0, 0.0])
    for _ in range(60):
        td.set(keys.ACTION, u)
        td = env.step(td)["next"]
        if env.skin.body_force.sum() > 1.0:
            break
    f = td.get(keys.TACTILE).numpy()
    assert f.shape == (n,)
    bf = env.skin.body_force  # (nbody, 2): sensed, unsensed
    assert bf.sum() > 1.0
    assert bf[:, 0].sum() == pytest.approx(float(f.sum()), rel=1e-5)  # no noise by default
    assert bf[:, 1].sum() == pytest.approx(env.skin.unsensed)
    assert td.get(keys.UNSENSED_FORCE).item() == pytest.approx(env.skin.unsensed, rel=1e-5)
    env.close()


def test_maze_rejects_a_robot_with_another_skin():
    from tactic.envs.maze import MazeConfig, MazeEnv

    with pytest.raises(ValueError, match="skin_layout='sim'"):
        MazeEnv(
            MazeConfig(images=False, skin_layout="kinova-22"),
            robot=load_robot("kinova3", skin="sim"),
        )
