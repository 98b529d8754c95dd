"""The `tactic` entry point and its verbs, run in-process and as a real subprocess."""

import json
import subprocess
import sys

import pytest

from tactic.cli import main


def test_help_lists_verbs(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in ("fit", "render", "bench"):
        assert verb in out


def test_python_dash_m():
    res = subprocess.run(
        [sys.executable, "-m", "tactic", "--help"], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and "render" in res.stdout


def test_unknown_verb():
    with pytest.raises(SystemExit):
        main(["nope"])


def test_render_writes_a_panel(tmp_path):
    import matplotlib.image as mpimg

    out = tmp_path / "maze.png"
    assert (
        main(
            [
                "render",
                "--task",
                "maze",
                "--seed",
                "0",
                "--out",
                str(out),
                "--size",
                "48",
                "--steps",
                "5",
                "--panel-only",  # the controller's panel alone (tests/test_render.py: the rest)
            ]
        )
        == 0
    )
    img = mpimg.imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 4 * img.shape[0] // 2
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_bench_kinematics_prints_json(capsys):
    assert main(["bench", "kinematics", "--batch", "4", "2", "--repeats", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["benchmark"] == "kinematics"
    assert res["results"]["taxel_jacobians_22"]["median_ms"] > 0


def test_fit_is_wired_to_lightning_cli(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fit", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--trainer" in out and "--model" in out and "--data" in out


def test_eval_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "eval",
        "--task",
        "maze",
        "--controller",
        "tactic-k",
        "--episodes",
        "1",
        "--seed",
        "2",
        "--out",
        str(out),
        "--max-steps",
        "30",
        "--video",
    ]
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "| tactic-k | 1 |" in table
    res = json.loads((out / "results.json").read_text())
    s = res["controllers"]["tactic-k"]
    assert s["episodes"] == 1 and 0 <= s["sr"] <= 100
    rows = (out / "episodes.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[0].startswith("controller,task,seed,success")
    assert (out / "tactic-k_seed2_forces.png").stat().st_size > 1000
    assert (out / "tactic-k_seed2.mp4").stat().st_size > 1000
    # resumable: a second run reuses the finished episode
    (out / "episodes" / "tactic-k" / "2.npz").unlink()
    assert main(args[:-1]) == 0
    assert not (out / "episodes" / "tactic-k" / "2.npz").exists()


def test_demo_runs_the_full_controller_on_shipped_checkpoints(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--episodes", "1", "--max-steps", "15", "--out", str(out)]) == 0
    assert "| tactic | 1 |" in capsys.readouterr().out
    assert (out / "results.json").exists()
    assert (out / "tactic_seed1000.mp4").stat().st_size > 1000


def test_eval_seeds_runs_exactly_the_named_seeds(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["eval", "--task", "maze", "--controller", "joint-p", "--max-steps", "3"]
    assert main([*base, "--seeds", "7", "2", "7", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["seeds"] == [7, 2] and res["controllers"]["joint-p"]["episodes"] == 2
    assert sorted(f.stem for f in (out / "episodes" / "joint-p").glob("*.json")) == ["2", "7"]
    with pytest.raises(SystemExit):  # the two ways of naming seeds do not mix
        main([*base, "--seeds", "1", "--episodes", "2", "--out", str(tmp_path / "x")])
    assert "without --seed and --episodes" in capsys.readouterr().err


def test_eval_suite_writes_a_report_per_paper_table(tmp_path):
    out = tmp_path / "suite"
    assert (
        main(
            [
                "eval",
                "--suite",
                "maze-ablations",
                "--task",
                "maze-v0",  # the shipped checkpoints' task
                "--episodes",
                "1",
                "--max-steps",
                "3",
                "--seed",
                "5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    report = (out / "report.md").read_text()
    assert report.count("\n## ") == 7  # six paper tables + the cost of the run
    for label in ("tactic-k@maze-v0-dynamic", "tactic@maze-v0-dynamic"):
        assert f"| {label} | 1 |" in report
        assert (out / "episodes" / label / "5.json").exists()
    assert "| tactic | " in report.split("## Cost of the run")[1]
    # the docs' tables beside the paper's numbers come from the same per-episode files
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "suite_tables.py"
    spec = importlib.util.spec_from_file_location("suite_tables", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    md = mod.tables(out, episodes=2, base_task="maze-v0")
    assert md.count("### ") == 7 and "| tactic-notac | 1 |" in md and "87.2" in md
    assert "Missing: " in md and "tactic (1 episodes)" in md
    assert mod.figure(out, tmp_path / "suite.png", base_task="maze-v0").stat().st_size > 1000
    for name in (
        "tactic-l",
        "tactic-k",
        "tactic-nocasa",
        "tactic-noqp",
        "tactic-novalue",
        "tactic-notac",
        "tactic-notacnomask",
    ):
        assert f"| {name} | 1 |" in report
    assert "not run" not in report


def test_eval_workers_reproduce_the_serial_run(tmp_path):
    """Episodes in spawned worker processes give the same rows as in this process."""
    common = [
        "eval",
        "--controller",
        "tactic-k",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--max-steps",
        "25",
        "--threads",
        "1",
    ]
    assert main([*common, "--out", str(tmp_path / "serial")]) == 0
    assert main([*common, "--out", str(tmp_path / "par"), "--workers", "2"]) == 0
    a = json.loads((tmp_path / "serial" / "results.json").read_text())["controllers"]["tactic-k"]
    b = json.loads((tmp_path / "par" / "results.json").read_text())["controllers"]["tactic-k"]
    for k in ("sr", "fv_mean", "jerk_mean", "action_mag_mean", "max_force_mean"):
        assert a[k] == b[k], k
    assert b["steps_per_s"] > 0 and b["wall_s"] > 0
    for seed in (7, 8):
        ra = json.loads(
            (tmp_path / "serial" / "episodes" / "tactic-k" / f"{seed}.json").read_text()
        )
        rb = json.loads((tmp_path / "par" / "episodes" / "tactic-k" / f"{seed}.json").read_text())
        assert ra["steps"] == rb["steps"] and ra["final_goal_dist"] == rb["final_goal_dist"]


def test_bench_ab_compares_a_git_ref_with_the_working_tree(tmp_path):
    """scripts/bench_ab.py: HEAD exported under another name runs beside the working tree."""
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True).returncode:
        pytest.skip("not a git checkout")
    spec = importlib.util.spec_from_file_location("bench_ab", root / "scripts" / "bench_ab.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.export_ref("HEAD", tmp_path)
    text = (tmp_path / "tactic_ref" / "planners" / "mppi.py").read_text()
    assert "from tactic_ref." in text and "from tactic." not in text
    sys.path.insert(0, str(tmp_path))
    try:
        rows = mod.compare([(8, 3)], repeats=3)
        ops = mod.count_ops([(8, 3)])
    finally:
        sys.path.remove(str(tmp_path))
        for name in [m for m in sys.modules if m == "tactic_ref" or m.startswith("tactic_ref.")]:
            del sys.modules[name]
    assert [r["active_contacts"] for r in rows] == [0, 2]
    assert all(r["ref_median_ms"] > 0 and r["new_median_ms"] > 0 for r in rows)
    # the working tree may differ from HEAD, but both count a non-trivial step
    assert all(o["ref_ops"] > 50 and o["new_ops"] > 50 for o in ops)


def test_eval_suite_reports_variants_whose_models_do_not_fit_the_task(tmp_path, monkeypatch):
    """A learned variant without a model of the task's own (here: a store holding only the
    original Maze's models at its top level) is reported, not run; the others run."""
    import tactic.checkpoints as ck

    store = tmp_path / "store"
    store.mkdir()
    for f in ck._base_dirs()[0].iterdir():
        if f.is_file():
            (store / f.name).symlink_to(f.resolve())
    monkeypatch.setattr(ck, "_base_dirs", lambda: [store])
    out = tmp_path / "sanity"
    args = ["eval", "--suite", "maze-ablations", "--episodes", "1", "--max-steps", "2"]
    assert main([*args, "--seed", "5", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "| tactic-k | 1 |" in report
    assert "**tactic not run**" in report and "'maze' subfolders" in report
