"""``tactic eval`` resumes only into records produced by the same settings (issue 15: 3, 6)."""

import json
import subprocess
import sys

import pytest

from tactic.cli import main


def _the_error_line(err: str) -> str:
    """The one error line of ``err``; other lines may only be log records (INFO ...)."""
    assert "Traceback" not in err, err
    lines = [line for line in err.strip().splitlines() if not line.startswith("INFO")]
    assert len(lines) == 1 and ": error: " in lines[0], err
    return lines[0]


def _eval(out, *extra, steps="4", seed="2"):
    return main(["eval", "--controller", "tactic-k", "--episodes", "1", "--seed", seed,
                 "--max-steps", steps, "--threads", "1", "--out", str(out), *extra])  # fmt: skip


def _record(out, seed=2):
    return json.loads((out / "episodes" / "tactic-k" / f"{seed}.json").read_text())


def _error(capsys, fn) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        fn()
    assert e.value.code == 2
    return _the_error_line(capsys.readouterr().err)


def test_a_rerun_with_other_settings_is_refused_then_rerun_on_request(tmp_path, capsys):
    out = tmp_path / "run"
    assert _eval(out) == 0
    first = _record(out)
    assert first["steps"] == 4 and first["provenance"]["max_steps"] == 4
    assert first["provenance"]["controller"] == "tactic-k"
    assert _eval(out) == 0  # same settings: the finished episode is reused
    assert _record(out) == first
    err = _error(capsys, lambda: _eval(out, steps="6"))
    assert f"{out}/episodes/tactic-k/2.json" in err and "max_steps 4 -> 6" in err
    assert "--overwrite-stale" in err
    assert _record(out) == first  # nothing was touched
    assert _eval(out, "--overwrite-stale", steps="6") == 0
    again = _record(out)
    assert again["steps"] == 6 and again["provenance"]["max_steps"] == 6
    res = json.loads((out / "results.json").read_text())
    assert res["controllers"]["tactic-k"]["episodes"] == 1


def test_records_of_an_older_version_are_not_reused(tmp_path, capsys):
    out = tmp_path / "run"
    assert _eval(out) == 0
    path = out / "episodes" / "tactic-k" / "2.json"
    rec = _record(out)
    rec["provenance"]["source_sha256"] = "0" * 64  # the code changed since
    path.write_text(json.dumps(rec))
    assert "tactic source 000000000000 ->" in _error(capsys, lambda: _eval(out))
    del rec["provenance"]  # written by tactic before records carried provenance
    path.write_text(json.dumps(rec))
    assert "recorded without provenance" in _error(capsys, lambda: _eval(out))


def test_a_corrupt_record_is_named_and_can_be_rerun(tmp_path, capsys):
    out = tmp_path / "run"
    assert _eval(out) == 0
    path = out / "episodes" / "tactic-k" / "2.json"
    good = path.read_text()
    path.write_text(good[: len(good) // 2])  # a torn write of an older version
    err = _error(capsys, lambda: _eval(out))
    assert str(path) in err and "unreadable episode record" in err
    assert _eval(out, "--overwrite-stale") == 0
    assert _record(out)["steps"] == 4


def test_results_are_standard_json_and_files_are_written_whole(tmp_path):
    out = tmp_path / "run"
    assert _eval(out) == 0  # 4 steps: no success, so no time to completion

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token} in results")

    res = json.loads((out / "results.json").read_text(), parse_constant=refuse)
    s = res["controllers"]["tactic-k"]
    assert s["sr"] == 0.0 and s["ttc_mean"] is None and s["ttc_std"] is None
    rec = json.loads((out / "episodes" / "tactic-k" / "2.json").read_text(), parse_constant=refuse)
    assert rec["ttc_s"] is None
    assert not [p for p in out.rglob(".*") if ".tmp-" in p.name]


def test_leftovers_of_dead_writers_go_and_live_writers_are_left_alone(tmp_path):
    out = tmp_path / "run"
    d = out / "episodes" / "tactic-k"
    d.mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    (d / f".2.json.tmp-{int(dead.stdout)}-0123abcd").write_text('{"succ')
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        live_tmp = d / f".2.json.tmp-{live.pid}-89abcdef"
        live_tmp.write_text('{"succ')  # an orphan of a killed run, still writing
        assert _eval(out) == 0
        assert live_tmp.exists()
        assert not (d / f".2.json.tmp-{int(dead.stdout)}-0123abcd").exists()
        assert _record(out)["steps"] == 4
    finally:
        live.kill()
        live.wait()


def test_planner_settings_are_applied_recorded_and_part_of_the_provenance(tmp_path, capsys):
    out = tmp_path / "run"
    assert _eval(out, "--set", "mppi.n_particles=12", "--set", "cost.w_u=2.5") == 0
    rec = _record(out)
    assert rec["provenance"]["overrides"] == {"cost.w_u": 2.5, "mppi.n_particles": 12}
    assert _eval(out, "--set", "cost.w_u=2.5", "--set", "mppi.n_particles=12") == 0  # same
    err = _error(capsys, lambda: _eval(out, "--set", "mppi.n_particles=12"))
    assert "overrides {'cost.w_u': 2.5, 'mppi.n_particles': 12} -> {'mppi.n_particles': 12}" in err
    # a record written before settings were recorded stands for the defaults
    plain = tmp_path / "plain"
    assert _eval(plain) == 0
    path = plain / "episodes" / "tactic-k" / "2.json"
    rec = _record(plain)
    del rec["provenance"]["overrides"]
    path.write_text(json.dumps(rec))
    assert _eval(plain) == 0
