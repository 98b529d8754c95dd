"""README.md cannot drift: every command in its code blocks runs, at smoke size, from a fresh
directory.

Each shell line of README's ``bash`` blocks runs through ``bash -c`` (so a line a shell would
read differently from what the README means, such as ``a | b`` meant as "a or b", fails), in
README order, from one fresh temporary directory (later lines read what earlier ones wrote,
as a user's would: ``tactic collect`` then ``tactic data info``). The Python blocks run as
scripts from the same directory.

Smoke size: the test appends options that shrink a command's work (fewer episodes and steps,
smaller images, fewer repeats; see ``SMOKE``), never options that change what it does; a
README line whose own option conflicts is rewritten to the smaller value (``--episodes 20``
becomes ``--episodes 1``). Lines marked "in a source checkout" in the README read the
checkout's ``configs/`` and ``scripts/``; the test points those paths at this checkout.

Deliberately not run (``SKIPPED``): the install line (it installs the package: CI's own
first step, which this test runs under) and ``python -m pytest -q`` (the test suite itself,
which holds this test).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# commands not run, and why (matched at the start of the line)
SKIPPED = {
    "pip install": "installs the package: CI's first step, which this test runs under",
    "python -m pytest": "the test suite itself, which contains this test",
}

# per command prefix: options appended (smaller work, same behaviour) and options whose
# README value is replaced by the smoke value
SMOKE: list[tuple[str, list[str]]] = [
    ("tactic render", ["--size", "32", "--view-size", "160", "90", "--steps", "2"]),
    ("tactic demo", ["--episodes", "1", "--max-steps", "3", "--video-size", "160", "90"]),
    ("tactic eval", ["--episodes", "1", "--max-steps", "3", "--video-size", "160", "90"]),
    (
        "tactic collect",
        [
            "--preset",
            "ci",
            "--expert",
            "0",
            "--random",
            "2",
            "--random-seconds",
            "1",
            "--image-size",
            "16",
        ],
    ),  # fmt: skip
    ("tactic data coverage", ["--states", "2", "--seeds", "0", "--every", "2"]),
    ("tactic fit", ["--trainer.fast_dev_run", "true"]),
    ("tactic bench kinematics", ["--repeats", "2", "--batch", "4", "2"]),
    (
        "tactic bench planner",
        ["--sizes", "8", "3", "--repeats", "2", "--steps", "2", "--trials", "1"],
    ),  # fmt: skip
    ("tactic bench controller", ["--steps", "2"]),
    ("tactic bench env", ["--steps", "2", "--image-size", "16"]),
    ("tactic bench world-model-gates", ["--seeds", "0", "--states", "2", "--candidates", "2"]),
]
# options that take a fixed number of values (the README's values are dropped when replaced)
N_VALUES = {"--view-size": 2, "--video-size": 2, "--batch": 2, "--sizes": 2}


def readme_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block of a markdown text."""
    return re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.M | re.S)


def shell_lines(body: str) -> list[str]:
    """The commands of a shell block: continuations joined, comments and blanks dropped."""
    body = body.replace("\\\n", " ")
    out = []
    for line in body.splitlines():
        line = re.sub(r"(^|\s)#.*$", "", line).strip()
        if line:
            out.append(line)
    return out


def _pairs(extra: list[str]) -> list[tuple[str, list[str]]]:
    """``["--a", "1", "--b", "2", "3"]`` -> ``[("--a", ["1"]), ("--b", ["2", "3"])]``."""
    out: list[tuple[str, list[str]]] = []
    for token in extra:
        if token.startswith("--"):
            out.append((token, []))
        else:
            out[-1][1].append(token)
    return out


def smoke(command: str) -> str:
    """``command`` at smoke size (see ``SMOKE``); checkout paths pointed at this checkout."""
    for prefix, extra in SMOKE:
        if not (command.startswith(prefix + " ") or command == prefix):
            continue
        parts = command.split()
        pairs = _pairs(extra)
        if prefix == "tactic eval" and "--video" not in parts:  # no video, no video size
            pairs = [(o, v) for o, v in pairs if o != "--video-size"]
        ours = {o for o, _ in pairs}
        kept, i = [], 0
        while i < len(parts):
            if parts[i] in ours:  # the README's value(s) of an option the smoke size sets
                i += 1 + N_VALUES.get(parts[i], 1)
                continue
            kept.append(parts[i])
            i += 1
        command = " ".join(kept + [t for o, v in pairs for t in (o, *v)])
        break
    for folder in ("configs/", "scripts/"):
        command = re.sub(rf"(?<![\w/.]){folder}", f"{ROOT}/{folder}", command)
    return command


def readme_commands() -> list[tuple[str, str]]:
    """(kind, text) in README order: ("sh", a shell line) or ("py", a Python block)."""
    out = []
    for lang, body in readme_blocks(README.read_text()):
        if lang in ("bash", "sh", "shell", "console"):
            out += [("sh", line) for line in shell_lines(body)]
        elif lang == "python":
            out.append(("py", body))
    return out


COMMANDS = readme_commands()


def test_the_readme_has_commands_and_the_skips_are_the_set_up_lines():
    skipped = [c for k, c in COMMANDS if k == "sh" and c.startswith(tuple(SKIPPED))]
    assert len(skipped) == 2 and len(COMMANDS) > 10
    assert not [c for k, c in COMMANDS if k == "sh" and "|" in c.replace("||", "")], (
        "a '|' in a README command is a shell pipe"
    )


def test_smoke_rewrites_options():
    assert smoke("tactic eval --task maze --episodes 20 --out x") == (
        "tactic eval --task maze --out x --episodes 1 --max-steps 3"
    )
    assert smoke("tactic bench kinematics") == "tactic bench kinematics --repeats 2 --batch 4 2"
    assert smoke("python scripts/suite_tables.py runs/s") == (
        f"python {ROOT}/scripts/suite_tables.py runs/s"
    )


@pytest.fixture(scope="module")
def fresh_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


def _env() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    # the package of this checkout, whichever is installed
    env["PYTHONPATH"] = f"{ROOT}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    env.setdefault("MUJOCO_GL", "egl")
    env["OMP_NUM_THREADS"] = "1"
    return env


@pytest.mark.slow
@pytest.mark.parametrize(
    "kind,command",
    COMMANDS,
    ids=[f"{i:02d}-{c.split(chr(10))[0][:40]}" for i, (_, c) in enumerate(COMMANDS)],  # fmt: skip
)
def test_readme_command_runs(kind, command, fresh_dir):
    if kind == "sh" and command.startswith(tuple(SKIPPED)):
        why = next(v for k, v in SKIPPED.items() if command.startswith(k))
        pytest.skip(why)
    if kind == "sh":
        argv = ["bash", "-c", f"set -euo pipefail; {smoke(command)}"]
    else:
        argv = [sys.executable, "-c", command]
    res = subprocess.run(argv, cwd=fresh_dir, env=_env(), capture_output=True, text=True,
                         timeout=1800)  # fmt: skip
    assert res.returncode == 0, (
        f"README command failed ({res.returncode}): {command}\n"
        f"ran: {argv[-1][:300]}\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}"
    )
