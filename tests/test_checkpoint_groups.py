"""A task's learned models come from its checkpoint subfolder, never from another task's."""

import pytest

from tactic.checkpoints import ENV_VAR, SHIPPED, checkpoint_dirs, resolve_checkpoint


@pytest.fixture
def store(tmp_path, monkeypatch):
    """Only the temporary store: the package's own folders are taken out of the search."""
    import tactic.checkpoints as ck

    monkeypatch.setattr(ck, "_base_dirs", lambda: [tmp_path / "shipped"])
    (tmp_path / "shipped" / "maze").mkdir(parents=True)
    for role in ("world_model", "self_collision_kinova3"):
        (tmp_path / "shipped" / SHIPPED[role]).write_bytes(b"top")
    (tmp_path / "shipped" / "maze" / SHIPPED["world_model"]).write_bytes(b"maze")
    monkeypatch.delenv(ENV_VAR, raising=False)
    return tmp_path / "shipped"


def test_group_subfolder_first_and_task_roles_never_fall_back(store):
    top = resolve_checkpoint(None, "world_model")
    assert top.read_bytes() == b"top"
    assert resolve_checkpoint(None, "world_model", group="maze").read_bytes() == b"maze"
    # the robot's self-collision net is not task-specific: it falls back to the top level
    p = resolve_checkpoint(None, "self_collision_kinova3", group="maze")
    assert p.read_bytes() == b"top"
    # a model of the task's role that the subfolder lacks is not taken from the top level
    (store / SHIPPED["draft"]).write_bytes(b"top")
    assert resolve_checkpoint(None, "draft", group="maze", required=False) is None
    with pytest.raises(FileNotFoundError, match="'maze' subfolders"):
        resolve_checkpoint(None, "draft", group="maze")
    assert checkpoint_dirs("maze", "draft") == [store / "maze"]


def test_a_user_store_is_searched_at_its_top_level_too(store, tmp_path, monkeypatch):
    import tactic.checkpoints as ck

    own = tmp_path / "own"
    own.mkdir()
    (own / SHIPPED["draft"]).write_bytes(b"own")
    monkeypatch.setenv(ENV_VAR, str(own))
    monkeypatch.setattr(ck, "_base_dirs", lambda: [own, store])
    assert resolve_checkpoint(None, "draft", group="maze").read_bytes() == b"own"


def test_maze_versions_name_their_checkpoint_folders():
    from tactic.envs import make

    assert make("maze", images=False).task.checkpoints == "maze"
    assert make("maze-v0", images=False).task.checkpoints is None


@pytest.mark.parametrize("role", ["tdmpc2", "dreamerv3", "diffusion_policy"])
def test_baselines_are_task_roles_found_in_their_group(store, role):
    (store / "maze" / SHIPPED[role]).write_bytes(b"maze")
    assert resolve_checkpoint(None, role, group="maze").read_bytes() == b"maze"
    # maze-dynamic shares the group; another task's group never gets the Maze's file
    from tactic.envs import make

    assert make("maze-dynamic", images=False).task.checkpoints == "maze"
    with pytest.raises(FileNotFoundError, match="train_baselines_v1.sh"):
        resolve_checkpoint(None, role, group="bed-bathing")


def test_the_top_level_diffusion_policy_serves_the_redesigned_maze_only(store):
    """checkpoints/diffusion_policy_maze.ckpt was trained on data/maze_v1_40 (task maze)."""
    from tactic.checkpoints import TOP_LEVEL_GROUP

    assert TOP_LEVEL_GROUP["diffusion_policy"][0] == "maze"
    (store / SHIPPED["diffusion_policy"]).write_bytes(b"top")
    # found for its task's group while the subfolder has none
    assert resolve_checkpoint(None, "diffusion_policy", group="maze").read_bytes() == b"top"
    # refused, with the reason, for the top level's own task (maze-v0) and for other tasks
    for group, name in ((None, "top level"), ("bed-bathing", "'bed-bathing'")):
        assert resolve_checkpoint(None, "diffusion_policy", group=group, required=False) is None
        with pytest.raises(FileNotFoundError, match=f"not used: it was trained on .*maze_v1_40"
                                                    f".*not (of the )?{name}"):  # fmt: skip
            resolve_checkpoint(None, "diffusion_policy", group=group)
    # a model trained on the redesigned Maze's paper-preset data takes precedence
    (store / "maze" / SHIPPED["diffusion_policy"]).write_bytes(b"maze")
    assert resolve_checkpoint(None, "diffusion_policy", group="maze").read_bytes() == b"maze"
    # other top-level task roles are still the original Maze's (group None)
    (store / SHIPPED["tdmpc2"]).write_bytes(b"top")
    assert resolve_checkpoint(None, "tdmpc2").read_bytes() == b"top"
    assert resolve_checkpoint(None, "tdmpc2", group="maze", required=False) is None


def test_the_shipped_diffusion_policy_resolves_for_maze_and_not_maze_v0(monkeypatch):
    """The checkout's own files (no store): the model card's task is the one it serves."""
    from tactic.envs import make

    monkeypatch.delenv(ENV_VAR, raising=False)
    maze, v0 = make("maze", images=False).task, make("maze-v0", images=False).task
    p = resolve_checkpoint(None, "diffusion_policy", group=maze.checkpoints)
    assert p.name == SHIPPED["diffusion_policy"]
    with pytest.raises(FileNotFoundError, match="maze_v1_40"):
        resolve_checkpoint(None, "diffusion_policy", group=v0.checkpoints)
