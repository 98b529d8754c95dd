"""Bad checkpoint files give an error that names the file and says what is wrong."""

import pickle
import re

import pytest
import torch

from tactic.models import DraftWorldModel, WorldModel
from tactic.models.value import GoalConditionedIQL

LOADERS = {
    "world_model": WorldModel.load,
    "draft": DraftWorldModel.load,
    "value": GoalConditionedIQL.load,
}


class RunsCode:
    """Unpickling this would call ``open(marker, "w")``: a stand-in for arbitrary code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.mark.parametrize("loader", LOADERS)
def test_an_empty_file_is_named_and_called_empty(loader, tmp_path):
    path = tmp_path / f"{loader}.ckpt"
    path.touch()
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}.* is empty \(0 bytes\)"):
        LOADERS[loader](path)


@pytest.mark.parametrize("loader", LOADERS)
def test_a_directory_is_reported_as_a_directory(loader, tmp_path):
    msg = rf"{re.escape(str(tmp_path))} is a directory, not a checkpoint"
    with pytest.raises(IsADirectoryError, match=msg):
        LOADERS[loader](tmp_path)


@pytest.mark.parametrize("loader", LOADERS)
def test_a_missing_or_truncated_file_is_named(loader, tmp_path):
    missing = tmp_path / "nope.ckpt"
    with pytest.raises(FileNotFoundError, match=rf"{re.escape(str(missing))} not found"):
        LOADERS[loader](missing)
    good = tmp_path / "good.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1000)}}, good)
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(good.read_bytes()[:500])
    with pytest.raises(ValueError, match=rf"{re.escape(str(cut))} is not a readable checkpoint"):
        LOADERS[loader](cut)


@pytest.mark.parametrize("loader", LOADERS)
def test_a_code_running_pickle_is_refused_and_nothing_runs(loader, tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"x": RunsCode(marker)}}, path)
    msg = rf"{re.escape(str(path))} cannot be loaded safely"
    with pytest.raises(pickle.UnpicklingError, match=msg):
        LOADERS[loader](path)
    assert not marker.exists()


def test_a_draft_teacher_that_is_a_directory_or_empty_is_named(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a directory"):
        DraftWorldModel(teacher=str(tmp_path))
    empty = tmp_path / "teacher.ckpt"
    empty.touch()
    with pytest.raises(ValueError, match=rf"{re.escape(str(empty))}.* is empty"):
        DraftWorldModel(teacher=str(empty))
