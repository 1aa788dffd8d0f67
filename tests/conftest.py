"""Test-wide setup: which tests need Blender, the shared fixtures, and the pure tests' guard;
a temporary folder of its own for every test; Hypothesis's examples the same on every run.

What is shared lives in the ``support`` package (``tests/support/``; its docstring lists what
is where); this file holds the fixtures and the marking.  Importing ``support`` puts
``sample_scenes/`` on ``sys.path`` (for ``scene_kit`` and the sample scripts).

The ``blender`` marker (pyproject.toml) is set here, never by hand.  A test is ``blender`` when

1. its module imports bpy, directly or through anything it imports (a Starbow module above
   ``addon/core``, a ``support`` scene builder, ``scene_kit``): :mod:`support.marking` reads the
   module's top-level imports, so a missing bpy is a collection error, never a skip; or
2. it uses, itself or through its fixtures, a fixture that needs Blender
   (:data:`BLENDER_FIXTURES`): ``bpy`` (Blender in this process, for a test whose module is
   otherwise pure), ``blender`` (the test or fixture starts Blender in a subprocess: the
   ``starbow`` command line that renders, a Blender script), or the scene fixtures below,
   which start it.

``pytest -m "not blender"`` runs the rest, the pure tests, and they must pass without Blender:
while a test that is not ``blender`` runs (its setup, call and teardown), bpy cannot be
imported, neither here (``sys.modules`` holds None for it and for Starbow's Blender layers) nor
in any process it starts (``PYTHONPATH`` leads to a ``bpy`` that raises ImportError).  So a
test that needs Blender but is not marked fails, in every run, instead of slowing the pure
run down.
"""

import contextlib
import os
import shutil
import sys
import tempfile

import pytest
from hypothesis import settings as hypothesis_settings

from support import HELPERS, marking, run  # (importing support puts sample_scenes/ on sys.path)

#: The property tests draw the same examples on every run and machine (no random seed, no
#: database of earlier failures), so that the suite gives the same answer every time;
#: ``HYPOTHESIS_PROFILE=explore`` draws new ones.
hypothesis_settings.register_profile("same-every-run", derandomize=True, database=None)
hypothesis_settings.register_profile("explore")
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "same-every-run"))

#: Fixtures that need Blender: a test using one (directly or through another fixture) is
#: ``blender``.
BLENDER_FIXTURES = frozenset({"bpy", "blender", "scenes", "farm_scenes"})

#: Starbow's layers above ``addon/core``, which import bpy (blocked while a pure test runs).
BLENDER_LAYERS = ("starbow.node_groups", "starbow.addon.blender", "starbow.addon.ui",
                  "starbow.addon.registration")


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------

@pytest.fixture(autouse=True)
def _own_temporary_folder(tmp_path_factory, monkeypatch):
    """Each test gets its own temporary folder (``tempfile``'s, and ``TMPDIR`` for the Blender
    processes it starts).  An unsaved file's maps are cached there
    (``<temp>/starbow_cache/untitled``, :func:`starbow.addon.blender.cache.cache_dir_for`): with
    one folder for all, a test reused the maps of an earlier test or an earlier run, or pruned
    them, depending on what ran before."""
    folder = str(tmp_path_factory.mktemp("temp"))
    monkeypatch.setattr(tempfile, "tempdir", folder)
    monkeypatch.setenv("TMPDIR", folder)


@pytest.fixture(scope="session")
def bpy():
    """Blender in this process, for a test or fixture of an otherwise pure module."""
    import bpy  # the fixture is the import (a missing bpy is an error)

    return bpy


@pytest.fixture(scope="session")
def blender():
    """Asked for by a test or fixture that starts Blender in a subprocess (the ``starbow``
    command line rendering, a Blender script, a helper script): it makes the test
    ``blender``.  Nothing to set up."""


@pytest.fixture(scope="module")
def starbow_registered(bpy):
    """Starbow's classes and property groups registered (``obj.starbow`` exists) while a
    module's tests run, and unregistered after them if this fixture registered them (other
    modules register the property groups themselves).  A module opts in with
    ``pytestmark = pytest.mark.usefixtures("starbow_registered")``."""
    from starbow.addon import registration  # Blender's layer: imported only once bpy is

    fresh = not hasattr(bpy.types.Object, "starbow")
    if fresh:
        registration.register()
    yield
    if fresh:
        registration.unregister()


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """The small test scenes of ``tests/helpers/make_scenes.py`` (``sky.blend``, ``nocam``,
    ``ortho``, ``workbench``), built once per module in a folder of its own."""
    d = tmp_path_factory.mktemp("scenes")
    run.python(os.path.join(HELPERS, "make_scenes.py"), d)
    return d


@pytest.fixture(scope="module")
def farm_scenes(tmp_path_factory):
    """``tests/helpers/make_farm_scene.py``'s ``anim.blend`` (the sky scene with a moving box,
    frames 1-8) and ``sky.blend``, once per module."""
    d = tmp_path_factory.mktemp("farm_scenes")
    run.python(os.path.join(HELPERS, "make_farm_scene.py"), d)
    return d


# --------------------------------------------------------------------------------------------
# Marking
# --------------------------------------------------------------------------------------------

def needs_blender(item):
    """Rule 1 or 2 of the module docstring."""
    return (marking.needs_blender(str(item.path))
            or not BLENDER_FIXTURES.isdisjoint(getattr(item, "fixturenames", ())))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if needs_blender(item):
            item.add_marker(pytest.mark.blender)


# --------------------------------------------------------------------------------------------
# The pure tests' guard
# --------------------------------------------------------------------------------------------

_STUBS = None  # a folder with bpy.py & co. that raise ImportError, for the pure tests' children
_MESSAGE = ("{name} is blocked here: this test is not marked 'blender' (it needs Blender but "
            "neither imports bpy nor uses a Blender fixture; see tests/conftest.py)")


def pytest_configure(config):
    global _STUBS
    _STUBS = tempfile.mkdtemp(prefix="starbow-no-bpy-")
    for name in sorted(marking.BLENDER_MODULES):
        with open(os.path.join(_STUBS, name + ".py"), "w") as f:
            f.write(f"raise ImportError({_MESSAGE.format(name=name)!r})\n")


def pytest_unconfigure(config):
    if _STUBS:
        shutil.rmtree(_STUBS, ignore_errors=True)


@contextlib.contextmanager
def _no_blender(item):
    if item.get_closest_marker("blender") is not None:
        yield
        return
    mp = pytest.MonkeyPatch()
    try:
        for name in list(sys.modules):
            if (name.split(".")[0] in marking.BLENDER_MODULES
                    or any(name == p or name.startswith(p + ".") for p in BLENDER_LAYERS)):
                mp.setitem(sys.modules, name, None)
        for name in (*marking.BLENDER_MODULES, *BLENDER_LAYERS):
            mp.setitem(sys.modules, name, None)
        mp.setenv("PYTHONPATH", os.pathsep.join(
            p for p in (_STUBS, os.environ.get("PYTHONPATH")) if p))
        yield
    finally:
        mp.undo()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    with _no_blender(item):
        yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    with _no_blender(item):
        yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    with _no_blender(item):
        yield
