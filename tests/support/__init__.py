"""What the tests and the benchmarks share: runners, scene builders, readers, references.

Nothing here is a test.  Tests import it as ``support`` (pytest puts ``tests/`` on ``sys.path``);
a benchmark or a subprocess script puts ``tests/`` there first (``sys.path.insert(0, TESTS)``)
and imports it the same way.  No test, benchmark or script imports a ``test_*`` module
(``tests/test_layers.py`` checks that): what two of them need lives here.

========================= ====================================================================
module                    what it holds
========================= ====================================================================
:mod:`.run`               subprocess runners: the ``starbow`` command line, a Python script, a
                          Blender script reporting one JSON line, a test module's own job
                          (Eevee, the GPU compositor) in a fresh process
:mod:`.images`            EXR readers (``read_rgb``, ``read_rgba``) and ``psnr``
:mod:`.sky`               the analytic sky (detail in every direction), views and camera aiming
:mod:`.colour_refs`       the independent colour references (colour-science, Planck's law)
:mod:`.moving_sphere`     the exact image of a sphere moving past a camera (its worldline)
:mod:`.moving_cube`       the same for a box (the Terrell cube): faces, checker cells
:mod:`.scenes`            bpy scene builders of the capture tests (emitters, the world field)
:mod:`.spectral_scenes`   bpy scenes around the camera of the spectral tests (lava, Eevee mix)
:mod:`.moving_sphere`     the analytic image of a sphere moving past a camera (numpy)
:mod:`.moving_scenes`     the moving-object tests' scene and render (bpy)
:mod:`.compositor_harness` a compositor-only scene to evaluate node groups (bpy)
:mod:`.farm`              a local Dask cluster (a scheduler and worker processes)
:mod:`.marking`           which test modules need Blender (read from their imports)
========================= ====================================================================

The modules that import bpy say so in their first line; the others run without Blender.
``tests/helpers/`` is not part of this package: it holds standalone scripts that a fresh
Python (with bpy) runs as a subprocess (``python tests/helpers/make_scenes.py OUT``), never
imports; :func:`.run.python` runs them.

Importing this package puts ``sample_scenes/`` on ``sys.path`` (the scene builders use
``sample_scenes/scene_kit.py``, the sample scenes' shared pieces).
"""

import os
import sys

TESTS = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOT = os.path.dirname(TESTS)
HELPERS = os.path.join(TESTS, "helpers")
SAMPLE_SCENES = os.path.join(ROOT, "sample_scenes")
BENCHMARKS = os.path.join(ROOT, "benchmarks")

if SAMPLE_SCENES not in sys.path:
    sys.path.insert(0, SAMPLE_SCENES)
