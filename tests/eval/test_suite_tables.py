"""scripts/suite_tables.py over several run folders: merged by variant, never counted twice."""

import json
from pathlib import Path

import pytest

from tactic.testing.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]


def _module():
    return load_script("suite_tables")


def _write(run: Path, controller: str, seed: int, success: bool, fv: int, fv_all: int) -> None:
    folder = run / "episodes" / controller
    folder.mkdir(parents=True, exist_ok=True)
    row = dict(controller=controller, task="maze", seed=seed, success=success, steps=100,
               ttc_s=2.5 if success else float("nan"), fv=fv, fv_all=fv_all, jerk=1.0,
               jerk_after_1s=1.0, action_mag=0.5, max_force=10.0, final_goal_dist=0.1,
               plan_ms_median=5.0, wall_s=3.0)  # fmt: skip
    (folder / f"{seed}.json").write_text(json.dumps(row))


def test_rows_of_several_run_folders_and_paired_fv_all(tmp_path):
    mod = _module()
    a, b = tmp_path / "a", tmp_path / "b"
    for seed in range(3):
        _write(a, "tactic", seed, True, fv=10, fv_all=20)
        _write(b, "tactic-notac", seed, seed == 0, fv=10 + seed, fv_all=20 + 3 * seed)
    rows = mod.load_rows([a, b])
    assert sorted(rows) == ["tactic", "tactic-notac"] and len(rows["tactic-notac"]) == 3
    md = mod.tables([a, b], only=["tactic", "tactic-notac"])
    # notac - tactic per seed: SR (0, -1, -1), FV (0, 1, 2), FV-all (0, 3, 6)
    line = next(ln for ln in md.splitlines() if ln.startswith("- tactic-notac"))
    assert "SR -66.7 points" in line and "FV +1.0" in line and "FV-all +3.0" in line
    assert "over 3 seeds" in line
    # the same variant in two folders would be counted twice: refused
    _write(b, "tactic", 5, True, fv=0, fv_all=0)
    with pytest.raises(ValueError, match="variant tactic is in both"):
        mod.load_rows([a, b])


def test_rows_are_in_seed_order_so_intervals_match_the_runs_summary(tmp_path):
    from tactic.eval.metrics import summarize

    mod = _module()
    # a kept record whose bootstrap intervals differ in file-name order (10 before 2)
    run = ROOT / "results" / "maze_v2" / "tactic"
    rows = mod.load_rows(run)["tactic"]
    assert [r["seed"] for r in rows] == list(range(60))
    want = json.loads((run / "results.json").read_text())["controllers"]["tactic"]
    got = summarize(rows)
    assert got["sr_ci95"] == pytest.approx(want["sr_ci95"])  # in seed order, as the run summarised
    assert got["fv_ci95"] == pytest.approx(want["fv_ci95"])
    # the same folder twice would count every episode twice: refused
    with pytest.raises(ValueError, match="named twice"):
        mod.load_rows([run, run.parent / "." / "tactic"])


def test_figure_title_names_the_one_run_folder(tmp_path, monkeypatch):
    mod = _module()
    run = tmp_path / "suite30"
    for seed in range(2):
        _write(run, "tactic", seed, True, fv=1, fv_all=1)
    titles = []
    import matplotlib.figure

    orig = matplotlib.figure.Figure.suptitle
    monkeypatch.setattr(matplotlib.figure.Figure, "suptitle",
                        lambda self, t, **kw: titles.append(t) or orig(self, t, **kw))  # fmt: skip
    mod.figure([run], tmp_path / "a.png")
    mod.figure([run, tmp_path / "other"], tmp_path / "b.png")
    assert titles[0].startswith("suite30:") and titles[1].startswith(f"{tmp_path.name}:")


def test_a_run_on_another_task_is_labelled_with_it(tmp_path):
    mod = _module()
    a, b = tmp_path / "a", tmp_path / "tactic-k@maze-dynamic"
    _write(a, "tactic-k", 0, True, fv=1, fv_all=1)
    _write(b, "tactic-k", 0, False, fv=5, fv_all=5)
    for f in (b / "episodes" / "tactic-k").glob("*.json"):  # a record of the dynamic Maze
        f.write_text(f.read_text().replace('"task": "maze"', '"task": "maze-dynamic"'))
    rows = mod.load_rows([a, b])  # not "tactic-k in both folders"
    assert sorted(rows) == ["tactic-k", "tactic-k@maze-dynamic"]
    assert rows["tactic-k@maze-dynamic"][0]["fv"] == 5
