"""rerun logging: a tiny .rrd written by RerunLogger, read back with rerun's own reader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tactic import keys
from tactic.eval.rerun_log import RerunLogger, force_colors
from tactic.testing.data import synthetic_episode


def _rerun_or_skip():
    try:
        import rerun  # noqa: F401  (fails when its pyarrow does not fit the installed numpy)
    except ImportError as e:
        pytest.skip(f"rerun-sdk not importable: {e}")


def _rows_per_entity(path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        if "step" in chunk.timeline_names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        elif chunk.is_static:
            rows.setdefault(chunk.entity_path + ":static", 0)
            rows[chunk.entity_path + ":static"] += chunk.num_rows
    return rows


def test_force_colors_ends():
    c = force_colors(np.array([0.0, 7.5, 15.0, 100.0]), 15.0)
    assert c[0].tolist() == [40, 90, 220] and c[2].tolist() == c[3].tolist() == [230, 30, 30]
    assert c[1].tolist() == [135, 60, 125]  # half of F_safe: the midpoint of the two ends


def test_rrd_round_trip(tmp_path, robot):
    _rerun_or_skip()
    steps = 4
    ep = synthetic_episode(steps, image_size=16, robot=robot)
    path = tmp_path / "ep.rrd"
    logger = RerunLogger(path, robot, f_safe=15.0, f_min=2.0, dt=0.025)
    on_step = logger.episode("joint-p")
    for t in range(steps):
        on_step(t, ep[t])
    logger.close()
    rows = _rows_per_entity(path)
    n_links = len(robot.link_names)
    for e in ("arm/links", "arm/skeleton", "skin/taxels", "skin/contact_normals",
              "tactile/max_force", "camera/rgb", "camera/depth", "camera/mask", "camera/seg"):
        assert rows.get(f"/joint-p/{e}") == steps, (e, rows)  # fmt: skip
    for j in robot.joint_names:
        assert rows[f"/joint-p/action/{j}"] == steps
    frames = [k for k in rows if k.startswith("/joint-p/arm/frames/")]
    assert len(frames) == n_links and all(rows[k] == steps for k in frames)
    assert rows["/joint-p/goal/ee:static"] == 1
    assert not any("/plan/" in k for k in rows)  # no planner: no planned paths


def test_planner_paths_logged(tmp_path, robot):
    """A real TACTIC-K controller: its best and mean sequences become EE paths."""
    _rerun_or_skip()
    from tactic.planners.controller import default_task, make_controller

    ctrl = make_controller("tactic-k", task=default_task(robot))
    ctrl.reset()
    ep = synthetic_episode(2, image_size=None, robot=robot)
    td = ep[0].clone()
    td.set(keys.Q, torch.tensor(robot.q_home, dtype=torch.float32))
    td.set(keys.TACTILE, torch.zeros(robot.n_taxels))
    ctrl(td)
    assert ctrl.mppi.best is not None
    path = tmp_path / "plan.rrd"
    logger = RerunLogger(path, robot, f_safe=15.0, f_min=2.0, dt=0.025)
    logger.episode("tactic-k")(0, td, ctrl)
    logger.close()
    rows = _rows_per_entity(path)
    assert rows["/tactic-k/plan/best_ee"] == 1 and rows["/tactic-k/plan/mean_ee"] == 1
    assert "/tactic-k/camera/rgb" not in rows  # no images in this observation


def test_missing_rerun_names_the_extra(monkeypatch, tmp_path, robot):
    import builtins

    real = builtins.__import__

    def no_rerun(name, *a, **k):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(ImportError, match=r"pip install 'tactic\[viz\]'"):
        RerunLogger(tmp_path / "x.rrd", robot, 15.0, 2.0, 0.025)


@pytest.mark.slow
def test_cli_eval_rerun(tmp_path):
    """``tactic eval --rerun``: the first episode of the run, logged step by step."""
    _rerun_or_skip()
    from tactic.cli.eval import main

    rrd = tmp_path / "ep.rrd"
    argv = ["--controller", "joint-p", "--episodes", "1", "--max-steps", "3",
            "--out", str(tmp_path / "run"), "--rerun", str(rrd)]  # fmt: skip
    assert main(argv) == 0
    rows = _rows_per_entity(rrd)
    steps = rows["/joint-p/skin/taxels"]
    assert 1 <= steps <= 3 and rows["/joint-p/camera/rgb"] == steps
    assert rows["/joint-p/camera/depth"] == steps and rows["/joint-p/camera/mask"] == steps
