"""Every docstring example in the package runs (``Examples:`` sections are tested code)."""

import doctest
import importlib
import pkgutil

import pytest

import tactic

# modules whose examples need optional extras or take long: skipped here, run by hand
SKIP = {"tactic.__main__"}


def _modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(tactic.__path__, "tactic.")]
    return sorted(n for n in names if n not in SKIP)


@pytest.mark.parametrize("name", _modules())
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, verbose=False)
    if result.attempted == 0:
        pytest.skip(f"{name} has no docstring examples")
    assert result.failed == 0, f"{result.failed} docstring example(s) of {name} failed"
