"""Worker processes stop with their parent: signals, kill -9, failures (issue 15: 7).

The parent is a real separate process running :func:`tactic.eval.pool.run_pool` on
``time.sleep`` items, so signals and ``kill -9`` reach it as they would reach ``tactic
eval``; workers are found by their parent pid in ``/proc``.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

PARENT = """
import sys, time
from tactic.eval.pool import Interrupted, run_pool, stop_on_signals

def done(i, value):
    print("done", i, flush=True)

with stop_on_signals():
    try:
        run_pool(time.sleep, [0.1, 60, 60, 60, 60, 60], 2, done)
    except Interrupted as e:
        print("interrupted", e.signum, flush=True)
        sys.exit(e.exit_code)
print("finished", flush=True)
"""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_parent():
    proc = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    assert proc.stdout.readline().strip() == "done 0"  # both workers started and ran an item
    deadline = time.monotonic() + 30
    workers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
        workers = [c for c in _children(proc.pid) if _is_worker(c)]
    assert len(workers) == 2, workers
    return proc, workers


def _wait_gone(pids, timeout=10.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_parent_cancels_the_queue_and_stops_the_workers(sig):
    proc, workers = _start_parent()
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig
    assert out.split() == ["interrupted", str(int(sig))]  # the queued items never ran
    assert _wait_gone(workers) == []


def test_workers_do_not_outlive_a_killed_parent():
    proc, workers = _start_parent()
    proc.kill()  # kill -9: no handler runs in the parent
    proc.wait(timeout=10)
    assert _wait_gone(workers, timeout=10) == []


def test_a_failing_item_stops_the_pool_with_the_workers_traceback():
    from tactic.eval.pool import run_pool

    seen = []
    with pytest.raises(RuntimeError, match="failed in a worker") as e:
        run_pool(time.sleep, [-1.0, 60.0, 60.0], 2, lambda i, v: seen.append(i))
    assert "ValueError" in str(e.value)  # sleep length must be non-negative
    assert seen == []  # the 60 s items were stopped, not waited for
    assert [c for c in _children(os.getpid()) if _is_worker(c)] == []


def _is_worker(pid: int) -> bool:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"multiprocessing.spawn" in cmd and b"spawn_main" in cmd and _alive(pid)
