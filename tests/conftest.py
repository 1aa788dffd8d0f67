"""Test-wide setup: ``sample_scenes/`` on ``sys.path``, so that the tests' scene builders can
``import scene_kit`` (the sample scenes' shared pieces, ``sample_scenes/scene_kit.py``)."""

import os
import sys

SAMPLE_SCENES = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                              os.pardir, "sample_scenes"))
if SAMPLE_SCENES not in sys.path:
    sys.path.insert(0, SAMPLE_SCENES)
