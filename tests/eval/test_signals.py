"""``tactic eval --workers 2`` interrupted for real: SIGINT summary, rerun after kill -9.

Slow (each starts ``tactic eval`` with two spawned workers that load torch and MuJoCo):
run with ``-m slow``. The mechanism itself is tested fast in ``test_pool.py``.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc"),
]

EPISODES = 6


def _argv(out: Path) -> list[str]:
    return [sys.executable, "-m", "tactic", "eval", "--controller", "tactic-k", "--episodes",
            str(EPISODES), "--seed", "0", "--max-steps", "120", "--threads", "1",
            "--workers", "2", "--out", str(out)]  # fmt: skip


def _workers(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*"):
        try:
            ppid = int((stat / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"spawn_main" in cmd:
            out.append(int(stat.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _finished(out: Path) -> list[Path]:
    return sorted((out / "episodes" / "tactic-k").glob("*.json"))


def _start_and_wait_for_an_episode(out: Path):
    log = open(out.parent / "eval.log", "wb")  # a file: a full pipe would block the run
    proc = subprocess.Popen(_argv(out), stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    log.close()
    deadline = time.monotonic() + 300
    workers: set[int] = set()
    while not _finished(out):
        assert proc.poll() is None, (out.parent / "eval.log").read_text()[-3000:]
        assert time.monotonic() < deadline, "no episode finished in 300 s"
        workers.update(_workers(proc.pid))
        time.sleep(0.05)
    workers.update(_workers(proc.pid))
    assert len(workers) == 2
    return proc, sorted(workers)


def _gone(pids, timeout=15.0) -> bool:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_sigint_cancels_the_queue_and_writes_the_summary_of_what_finished(tmp_path):
    out = tmp_path / "run"
    proc, workers = _start_and_wait_for_an_episode(out)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert proc.returncode == 130, (tmp_path / "eval.log").read_text()[-3000:]
    assert _gone(workers)
    res = json.loads((out / "results.json").read_text())
    assert res["interrupted"] == "SIGINT"
    n = len(_finished(out))
    assert 1 <= n < EPISODES  # queued episodes did not run
    assert res["controllers"]["tactic-k"]["episodes"] == n
    assert len((out / "episodes.csv").read_text().splitlines()) == n + 1


def test_a_rerun_right_after_kill_9_completes(tmp_path):
    out = tmp_path / "run"
    proc, workers = _start_and_wait_for_an_episode(out)
    proc.kill()
    proc.wait(timeout=10)
    # rerun at once, while the orphans may still be alive and writing
    rerun = subprocess.run(_argv(out), capture_output=True, timeout=600,
                           env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr.decode()[-3000:]
    assert _gone(workers)
    res = json.loads((out / "results.json").read_text())
    assert res["controllers"]["tactic-k"]["episodes"] == EPISODES and "interrupted" not in res
    assert len(_finished(out)) == EPISODES
    assert not [p for p in out.rglob(".*") if ".tmp-" in p.name]
