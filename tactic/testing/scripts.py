"""Import a source checkout's ``scripts/<name>.py`` as a module (the scripts are not installed)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` of the checkout this package was imported from."""
    path = ROOT / "scripts" / f"{name}.py"
    if not path.exists():
        raise FileNotFoundError(f"{path}: not a source checkout (the scripts are not installed)")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
