import pytest


@pytest.fixture(scope="module")
def maze_v0():
    """An image-free ``maze-v0`` task (the 22-pad hardware skin), shared by a module."""
    from tactic.envs import make

    env = make("maze-v0", seed=0, images=False)
    yield env
    env.close()
