"""Result files written so that a killed or concurrent writer never leaves a half file.

Every file of an evaluation run is written to a hidden temporary name in its own folder and
renamed into place (``os.replace`` is atomic on POSIX and Windows): a reader sees the old
file or the new one, never a torn one, and two processes writing the same episode (a rerun
and an orphan of a killed run) both succeed, the last rename winning with the same content.

Temporary names carry the writer's process id, ``.<name>.tmp-<pid>-<token>[<suffix>]``, so
a later run can tell a dead writer's leftover (removed) from a live writer's file (left
alone): :func:`temp_files`.

Examples:
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> d = Path(tempfile.mkdtemp())
    >>> write_json_atomic(d / "r.json", {"ttc_s": float("nan"), "fv": 3})
    >>> json.loads((d / "r.json").read_text())
    {'ttc_s': None, 'fv': 3}
    >>> [p.name for p in d.iterdir()]
    ['r.json']
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path

import numpy as np

_TMP = re.compile(r"^\.(?P<name>.+)\.tmp-(?P<pid>\d+)-[0-9a-f]{8}(?:\.[A-Za-z0-9]+)?$")


def temp_path(path: Path, keep_suffix: bool = False) -> Path:
    """A hidden temporary sibling of ``path`` owned by this process.

    ``keep_suffix`` ends the name with ``path``'s suffix too, for writers that choose the
    format from it (matplotlib, OpenCV).
    """
    path = Path(path)
    tail = path.suffix if keep_suffix else ""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}{tail}")


@contextlib.contextmanager
def atomic_path(path: str | Path, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``, on error it is removed.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> out = Path(tempfile.mkdtemp()) / "a.txt"
        >>> with atomic_path(out) as tmp:
        ...     _ = tmp.write_text("done")
        >>> out.read_text()
        'done'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path, keep_suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file (flushed to disk) and a rename."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())


def finite_json(obj):
    """``obj`` with NumPy scalars and arrays made plain and non-finite floats made ``None``.

    JSON has no NaN or infinity; Python's ``json`` writes the non-standard tokens ``NaN`` and
    ``Infinity`` that other readers reject. A value that does not exist (the time to
    completion of a failed episode) is ``null`` instead.
    """
    if isinstance(obj, dict):
        return {str(k): finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_json(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json_atomic(path: str | Path, obj) -> None:
    """Write ``obj`` as standard JSON (no NaN tokens: see :func:`finite_json`), atomically."""
    write_text_atomic(path, json.dumps(finite_json(obj), indent=1, allow_nan=False) + "\n")


def pid_alive(pid: int) -> bool:
    """Whether a process with id ``pid`` exists (it may belong to another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def temp_files(folder: str | Path) -> tuple[list[Path], list[tuple[Path, int]]]:
    """Temporary files under ``folder`` (recursively): ``(dead, live)``.

    ``dead``: left by a process that no longer exists (safe to remove). ``live``: being
    written by a running process, with its pid (an orphan of a killed run, or a second run
    into the same folder); their renames are atomic, so they need no waiting for.
    """
    dead, live = [], []
    folder = Path(folder)
    if not folder.is_dir():
        return dead, live
    for p in folder.rglob(".*.tmp-*"):
        m = _TMP.match(p.name)
        if m is None or not p.is_file():
            continue
        pid = int(m["pid"])
        if pid != os.getpid() and pid_alive(pid):
            live.append((p, pid))
        elif pid != os.getpid():
            dead.append(p)
    return dead, live
