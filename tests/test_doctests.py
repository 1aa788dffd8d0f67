"""The examples in the pure layer's docstrings run, and give what they say."""

import doctest
import importlib
import os
import pkgutil

import pytest

import starbow.addon.core as core

PURE = sorted(m.name for m in pkgutil.iter_modules(core.__path__, core.__name__ + "."))


def test_the_pure_layer_is_found():
    assert "starbow.addon.core.settings" in PURE and "starbow.addon.core.optics" in PURE


@pytest.mark.parametrize("name", PURE)
def test_doctests(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             raise_on_error=False, report=True)
    assert result.failed == 0, f"{result.failed} doctest(s) of {name} failed"


def test_there_are_doctests():
    """At least the modules that carry examples have them collected (a check on the check)."""
    finder = doctest.DocTestFinder()
    counted = {n: sum(len(t.examples) for t in finder.find(importlib.import_module(n)))
               for n in PURE}
    assert counted["starbow.addon.core.settings"] >= 5
    assert counted["starbow.addon.core.circle_fit"] >= 2
    assert sum(counted.values()) >= 15, counted


def test_a_wrong_example_fails(tmp_path):
    import types

    mod = types.ModuleType("fake")
    mod.__doc__ = ">>> 1 + 1\n3\n"
    assert doctest.testmod(mod, report=False).failed == 1
    assert os.path.isdir(tmp_path)
