"""Subprocess runners: the ``starbow`` command line, scripts, a test module's jobs (no bpy here).

Every Blender the tests start runs in a process of its own through these (a fresh bpy, like a
new Blender), so a crash in C (Eevee without an EGL context) fails one test, not the run.

* :func:`starbow` / :func:`starbow_bg`: ``python -m starbow.addon.app.cli ARGS``, waited for or
  in the background;
* :func:`python`: a script (``tests/helpers/...``, or ``"-c", code``) that must succeed;
* :func:`run_script`: a Blender session script after :data:`PRELUDE`, which reports one
  ``REPORT {json}`` line;
* :func:`job` / :func:`eevee_job`: a function of a test module run in a fresh process
  (``python tests/test_x.py NAME OUT``, the module's ``if __name__ == "__main__":``
  :func:`jobs_main`), for the Eevee and GPU-compositor parts that may abort the process;
* :func:`gpu_compositor_probe`: skips a test only when a Starbow-free probe
  (``tests/helpers/gpu_probe.py``) says that Blender's GPU compositor device is absent.

The timeouts are hang guards, never timings (speed is measured in benchmarks).
"""

import ctypes.util
import json
import os
import subprocess
import sys
import textwrap

import pytest

from . import HELPERS, TESTS

#: The command line, as a subprocess runs it.
CLI = (sys.executable, "-m", "starbow.addon.app.cli")


def starbow(*args, env=None, timeout=600, cwd=None):
    """Run ``starbow ARGS`` (``env`` adds to this process's environment) and wait for it."""
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env={**os.environ, **(env or {})})


def starbow_bg(*args):
    """Start ``starbow ARGS`` in the background, its output piped."""
    return subprocess.Popen([*CLI, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def python(*argv, timeout=300, cwd=None):
    """Run ``python ARGV`` (a script path and its arguments, or ``"-c", code, ...``); it must
    exit 0 (else the test fails with the end of its stderr)."""
    p = subprocess.run([sys.executable, *map(str, argv)], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd)
    assert p.returncode == 0, p.stderr[-2000:]
    return p


#: What every :func:`run_script` script starts with: ``report(**kw)`` prints the one line the
#: test reads; ``read_rgb``, ``exr_output``, ``f12``, ``op_error`` and ``live_steps`` are the
#: tests' common steps.  ``tests/`` goes on the script's ``sys.path`` (for ``support``).
PRELUDE = '''
import json, math, os, sys
import numpy as np
import bpy

sys.path.insert(0, ''' + repr(TESTS) + ''')
from support.images import read_rgb


def report(**kw):
    print("REPORT " + json.dumps(kw), flush=True)

def exr_output(scene):
    # 5.2/5.3 default to the GPU compositor, which headless prints EGL errors on stderr.
    scene.render.compositor_device = "CPU"
    ims = scene.render.image_settings
    ims.media_type = "IMAGE"
    ims.file_format = "OPEN_EXR"
    ims.color_depth = "32"

def f12(scene, path):
    """What F12 gives with the scene's own compositor (no Starbow Python involved)."""
    res = bpy.ops.render.render(scene=scene.name)
    assert "FINISHED" in res, res
    bpy.data.images["Render Result"].save_render(filepath=str(path), scene=scene)
    return read_rgb(path)

def op_error(fn):
    """Run an operator that must fail; return its one-line message and its result."""
    try:
        return "no error", sorted(fn())
    except RuntimeError as e:
        return str(e), "raised"

def live_steps(session, limit=20):
    """Drive a Live session as its timer does (background bpy has none): ``tick()`` until
    it shows a map ("done", "cached"), ``limit`` ticks at most; returns what each said."""
    out = []
    for _ in range(limit):
        out.append(session.tick())
        if out[-1] in ("done", "cached"):
            return out
    return out
'''


def run_script(tmp_path, name, code, *args, timeout=300, env=None):
    """Run :data:`PRELUDE` + ``code`` as ``tmp_path/NAME.py ARGS`` in a fresh bpy; it must exit
    0.  Returns ``(the last REPORT's dict, the process)``."""
    script = tmp_path / f"{name}.py"
    script.write_text(PRELUDE + textwrap.dedent(code))
    p = subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True,
                       text=True, timeout=timeout, cwd=str(tmp_path),
                       env=dict(os.environ, **(env or {})))
    assert p.returncode == 0, p.stdout[-3000:] + "\n" + p.stderr[-3000:]
    line = [l for l in p.stdout.splitlines() if l.startswith("REPORT ")][-1]
    return json.loads(line[len("REPORT "):]), p


def job(test_file, name, *args, timeout=600, cwd=None):
    """Run the job ``name`` of the test module ``test_file`` in a fresh process
    (``python TEST_FILE NAME ARGS``: the module's :func:`jobs_main`); returns the process."""
    return subprocess.run([sys.executable, os.path.abspath(test_file), name, *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd)


def eevee_job(test_file, name, *args, timeout=600, cwd=None):
    """:func:`job` for an Eevee job: fails the test, saying why, where Mesa's EGL is missing
    or the process exited non-zero (a SIGABRT: Eevee could not get an EGL/OpenGL context)."""
    if ctypes.util.find_library("EGL") is None:
        pytest.fail("Eevee needs Mesa's EGL (libEGL not found): "
                    "apt install libegl1 libegl-mesa0 libgl1-mesa-dri")
    proc = job(test_file, name, *args, timeout=timeout, cwd=cwd)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr)[-2000:]
        hint = (" (SIGABRT: Eevee could not get an EGL/OpenGL context; is Mesa's EGL installed? "
                "apt install libegl1 libegl-mesa0 libgl1-mesa-dri)"
                if proc.returncode in (-6, 134) else "")
        pytest.fail(f"Eevee subprocess ({os.path.basename(test_file)} {name}) exited with "
                    f"{proc.returncode}{hint}:\n{tail}")
    return proc


def jobs_main(jobs, argv=None):
    """A test module's ``if __name__ == "__main__":``: run ``jobs[NAME](OUT)`` for
    ``python test_x.py NAME OUT``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] in jobs:
        jobs[argv[0]](argv[1])
    else:
        sys.exit(f"usage: {os.path.basename(sys.argv[0])} {'|'.join(jobs)} OUT")


def gpu_compositor_probe(tmp_path):
    """Skip (the GPU compositor device is absent) only when a Starbow-free probe says so."""
    p = subprocess.run([sys.executable, os.path.join(HELPERS, "gpu_probe.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    if "GPU USABLE" not in p.stdout:
        pytest.skip("capability absent: Blender's GPU compositor device cannot render here "
                    f"(probe exit {p.returncode}: {(p.stdout + p.stderr)[-300:]})")
