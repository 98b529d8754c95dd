"""Result files: atomic writes, standard JSON, and telling dead writers from live ones."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tactic.eval.files import (
    atomic_path,
    finite_json,
    pid_alive,
    temp_files,
    temp_path,
    write_json_atomic,
)


def _strict_loads(text: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_json_has_no_nan_tokens(tmp_path):
    obj = {"ttc": float("nan"), "inf": float("inf"), "a": np.float32(1.5), "v": np.arange(2)}
    write_json_atomic(tmp_path / "r.json", obj)
    back = _strict_loads((tmp_path / "r.json").read_text())
    assert back == {"ttc": None, "inf": None, "a": 1.5, "v": [0, 1]}
    assert finite_json([np.float64("nan"), 2]) == [None, 2]


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    out = tmp_path / "r.json"
    out.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_temp_names_keep_the_suffix_when_asked(tmp_path):
    assert temp_path(tmp_path / "a.mp4", keep_suffix=True).suffix == ".mp4"
    assert not temp_path(tmp_path / "a.json").name.endswith(".json")  # not globbed as a result


def test_dead_writers_are_told_from_live_ones(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead_pid = int(dead.stdout)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert pid_alive(live.pid) and not pid_alive(dead_pid)
        d = tmp_path / "episodes" / "x"
        d.mkdir(parents=True)
        (d / f".3.json.tmp-{dead_pid}-0123abcd").write_text("{")
        (d / f".4.json.tmp-{live.pid}-0123abcd").write_text("{")
        (d / ".notes").write_text("a user's file, not ours")
        gone, writing = temp_files(tmp_path)
        assert [p.name for p in gone] == [f".3.json.tmp-{dead_pid}-0123abcd"]
        assert [(p.name, pid) for p, pid in writing] == [
            (f".4.json.tmp-{live.pid}-0123abcd", live.pid)
        ]
    finally:
        live.kill()
        live.wait()
