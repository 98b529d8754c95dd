"""Bad arguments of ``tactic eval`` / ``fit`` / ``demo``: one clear line and exit status 2."""

import pytest

from tactic.cli import main


def _the_error_line(err: str) -> str:
    """The one error line of ``err``; other lines may only be log records (INFO ...)."""
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("INFO")]
    assert len(lines) == 1 and ": error: " in lines[0], err
    return lines[0]


def _one_line_error(capsys, argv) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return _the_error_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--task", "nope"], "unknown task 'nope'; known tasks: ["),
        (["--episodes", "0"], "argument --episodes: must be positive (>= 1), got 0"),
        (["--episodes", "-1"], "argument --episodes: must be positive (>= 1), got -1"),
        (["--max-steps", "0"], "argument --max-steps: must be positive"),
        (["--max-steps", "-5"], "argument --max-steps: must be positive (>= 1), got -5"),
        (["--seed", "-1"], "argument --seed: must be non-negative (>= 0), got -1"),
        (["--threads", "-1"], "argument --threads: must be positive"),
        (["--workers", "0"], "argument --workers: must be positive"),
        (["--episodes", "x"], "argument --episodes: expected an integer, got 'x'"),
        (["--controller", "tactic-kk"], "unknown controller 'tactic-kk'; known: ["),
        (["--draft", "/nonexistent/d.ckpt"], "--draft checkpoint /nonexistent/d.ckpt not found"),
        (["--checkpoints", "/nonexistent"], "--checkpoints /nonexistent is not a directory"),
        (["--world-model", "__file__"], "given, but no selected controller (tactic-k) takes it"),
        (["--set", "hybrid.w_goal=3"], "--set hybrid.w_goal given, but no selected controller"),
        (["--set", "mppi.n_particle=3"], "MPPIConfig has no field 'n_particle'"),
        (["--set", "mppi.n_particles=x"], "mppi.n_particles=x: expected int"),
        (["--set", "cost.f_safe=3"], "cost.f_safe is the task's"),
        (["--set", "w_goal"], "expected SECTION.FIELD=VALUE"),
    ],
)
def test_eval_rejects_bad_arguments_in_one_line(tmp_path, capsys, args, expected):
    args = [str(tmp_path / "wm.ckpt") if a == "__file__" else a for a in args]
    (tmp_path / "wm.ckpt").write_bytes(b"not empty")
    out = tmp_path / "run"
    err = _one_line_error(capsys, ["eval", "--out", str(out), *args])
    assert err.startswith("tactic eval: error: ") and expected in err, err
    assert not out.exists()  # nothing was written


def test_eval_out_naming_a_file(tmp_path, capsys):
    f = tmp_path / "results.txt"
    f.write_text("a user's file")
    err = _one_line_error(capsys, ["eval", "--out", str(f), "--episodes", "1"])
    assert f"--out {f} is a file, not a folder" in err
    assert f.read_text() == "a user's file"


def test_eval_with_an_empty_checkpoint_names_the_file(tmp_path, capsys):
    empty = tmp_path / "value.ckpt"
    empty.write_bytes(b"")
    err = _one_line_error(capsys, ["eval", "--controller", "tactic", "--value", str(empty),
                                   "--out", str(tmp_path / "r")])  # fmt: skip
    assert f"--value checkpoint {empty} is empty" in err


def test_fit_with_a_missing_dataset_says_so_in_one_line(tmp_path, capsys):
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[2] / "configs" / "maze" / "world_model_cpu.yaml"
    missing = tmp_path / "no_such_dataset"
    err = _one_line_error(
        capsys, ["fit", "--config", str(cfg), "--data.init_args.root", str(missing)]
    )
    assert err == f"tactic fit: error: dataset {missing} does not exist"


def test_demo_takes_the_checkpoint_options(tmp_path, capsys):
    missing = tmp_path / "wm.ckpt"
    err = _one_line_error(capsys, ["demo", "--world-model", str(missing), "--out",
                                   str(tmp_path / "d")])  # fmt: skip
    assert f"--world-model checkpoint {missing} not found" in err
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["demo", "--help"])
    assert e.value.code == 0
    help_text = capsys.readouterr().out
    for option in ("--world-model", "--draft", "--value", "--self-collision", "--checkpoints"):
        assert option in help_text
