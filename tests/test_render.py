"""``tactic render``: a picture of every registered task (third-person view + the controller's)."""

import matplotlib.image as mpimg
import pytest

from tactic.cli import main
from tactic.envs import ENVS

SMALL = ["--size", "32", "--view-size", "160", "90", "--steps", "2", "--seed", "0"]


def test_render_all_writes_a_picture_of_every_task(tmp_path, capsys):
    out = tmp_path / "pics"
    assert main(["render", "--task", "all", "--out", str(out), *SMALL]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{t}.png" for t in ENVS)
    assert len(capsys.readouterr().out.split()) == len(ENVS)  # one path printed per task
    for task in ENVS:
        img = mpimg.imread(out / f"{task}.png")
        h, w = img.shape[:2]
        # the scene on top (16:9) over the controller's row: taller than the panel alone
        assert img.ndim == 3 and w > 1000 and h > 0.5 * w, task
        top = img[int(0.1 * h) : int(0.6 * h), :, :3]
        assert top.std() > 0.05, task  # the scene, not a blank canvas
        # the Maze's red poles are in the third-person view
        red = (top[..., 0] > 0.5) & (top[..., 1] < 0.3) & (top[..., 2] < 0.3)
        assert red.sum() > 50, task


def test_render_one_task_and_refusals(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["render", "--task", "nope"])
    assert "known tasks" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["render", "--task", "all", "--out", str(tmp_path / "x.png")])
    assert "must be a folder" in capsys.readouterr().err
