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
