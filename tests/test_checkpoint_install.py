"""Shipped checkpoints are found after any install: package data, $TACTIC_CHECKPOINTS, errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tactic import checkpoints
from tactic.checkpoints import (
    ENV_VAR,
    NOT_SHIPPED,
    PACKAGE_DIR,
    SHIPPED,
    checkpoint_dirs,
    resolve_checkpoint,
)

ROOT = Path(__file__).resolve().parents[1]


def test_package_dir_holds_every_shipped_file():
    """tactic/shipped (the package data) is the checkout's checkpoints/, every role in it."""
    pkg = Path(checkpoints.__file__).resolve().parent / PACKAGE_DIR
    assert pkg.is_dir()
    groups = [d for d in pkg.iterdir() if d.is_dir()]  # task subfolders (maze/)
    for role, name in SHIPPED.items():  # at the top level (maze-v0) or for a task
        found = (pkg / name).is_file() or any((g / name).is_file() for g in groups)
        assert found or role in NOT_SHIPPED, role
    assert pkg.resolve() == (ROOT / "checkpoints").resolve()
    # listed once, not again as the checkout's folder
    resolved = [d.resolve() for d in checkpoint_dirs()]
    assert len(resolved) == len(set(resolved))


def test_env_dir_comes_first(tmp_path, monkeypatch):
    (tmp_path / SHIPPED["k_spr_maze"]).write_text("{}")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert checkpoint_dirs()[0] == tmp_path
    assert resolve_checkpoint(None, "k_spr_maze") == tmp_path / SHIPPED["k_spr_maze"]


def test_missing_lists_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    monkeypatch.setattr(checkpoints, "PACKAGE_DIR", "no-such-dir")
    monkeypatch.setattr(checkpoints, "__file__", str(tmp_path / "pkg" / "checkpoints.py"))
    with pytest.raises(FileNotFoundError) as e:
        resolve_checkpoint(None, "world_model")
    msg = str(e.value)
    assert str(tmp_path) in msg and ENV_VAR in msg and "--checkpoints DIR" in msg


@pytest.mark.slow
def test_non_editable_install_finds_checkpoints(tmp_path):
    """``pip install --target`` (a wheel build, no source tree) resolves every shipped role."""
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT)],
        check=True, cwd=tmp_path, capture_output=True,
    )  # fmt: skip
    code = (
        "import tactic, tactic.checkpoints as c; "
        "print(tactic.__file__); "
        "[print(c.resolve_checkpoint(None, r)) for r in sorted(c.SHIPPED)]"
    )
    env = {k: v for k, v in os.environ.items() if k != ENV_VAR}
    env["PYTHONPATH"] = str(target)
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, cwd=tmp_path, env=env,
        capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    assert Path(out[0]).is_relative_to(target)  # the installed copy, not the checkout
    assert len(out) == 1 + len(SHIPPED)
    for p in out[1:]:
        assert Path(p).is_relative_to(target / "tactic" / PACKAGE_DIR) and Path(p).is_file()
        src = ROOT / "checkpoints" / Path(p).name
        assert Path(p).stat().st_size == src.stat().st_size
