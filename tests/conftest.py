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

    return load_robot()


@pytest.fixture(scope="session")
def scene(robot):
    """The arm's compiled scene (with taxel sites): (model, data, index)."""
    from tactic.envs.scene import compile_arm_scene

    return compile_arm_scene(robot)
