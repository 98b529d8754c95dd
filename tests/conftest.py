import os

# software off-screen rendering for every test that renders
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

# the test workloads are tiny: one thread avoids OpenMP contention (tens of times slower
# when the machine is busy) and makes timings of the suite predictable
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def robot():
    from tactic.robots import load_robot

    return load_robot("kinova3")


@pytest.fixture(scope="session")
def scene(robot):
    """Compiled Maze scene (with taxel sites) and its index."""
    import mujoco

    from tactic.envs.scene import SceneConfig, build_spec, index_scene

    cfg = SceneConfig()
    model = build_spec(robot, cfg).compile()
    return model, mujoco.MjData(model), index_scene(model, robot, cfg.n_poles)
