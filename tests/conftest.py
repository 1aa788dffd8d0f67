"""Test-wide setup: ``sample_scenes/`` on ``sys.path``, so that the tests' scene builders can
``import scene_kit`` (the sample scenes' shared pieces, ``sample_scenes/scene_kit.py``); a
temporary folder of its own for every test; Hypothesis's examples the same on every run."""

import os
import sys
import tempfile

import pytest
from hypothesis import settings as hypothesis_settings

#: The property tests draw the same examples on every run and machine (no random seed, no
#: database of earlier failures), so that the suite gives the same answer every time;
#: ``HYPOTHESIS_PROFILE=explore`` draws new ones.
hypothesis_settings.register_profile("same-every-run", derandomize=True, database=None)
hypothesis_settings.register_profile("explore")
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "same-every-run"))

SAMPLE_SCENES = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                              os.pardir, "sample_scenes"))
if SAMPLE_SCENES not in sys.path:
    sys.path.insert(0, SAMPLE_SCENES)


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
