"""Small helpers shared by the benchmark scripts (not part of the extension)."""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def median_time(fn, repeats=7, warmup=1):
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def import_revision(rev, name="starbow_base"):
    """Import Starbow as it was at git revision ``rev`` under the package name ``name``.

    For before/after figures measured in one process, interleaved (a shared machine's load
    drifts over both alike): ``git archive rev`` into a temporary folder that stays on
    ``sys.path`` for the rest of the process.  Returns the package module.
    """
    import importlib
    import io
    import os
    import subprocess
    import sys
    import tarfile
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    data = subprocess.run(["git", "-C", root, "archive", "--format=tar", rev],
                          check=True, capture_output=True).stdout
    folder = tempfile.mkdtemp(prefix="starbow_rev_")
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(os.path.join(folder, name), filter="data")
    sys.path.insert(0, folder)
    return importlib.import_module(name)


def cpu_seconds():
    """User + system CPU seconds of this process so far (all its threads)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def shot_parser(description, size, samples, repeats=3):
    """The options of a benchmark measured on one of ``benchmarks/bench_defaults.py``'s shots:
    ``--size W H`` and ``--samples`` (the shot built), ``--repeats``, and the hidden
    ``--blend`` and ``--tmp`` of its child run (:func:`run_on_shot`)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--size", nargs=2, type=int, default=size)
    ap.add_argument("--samples", type=int, default=samples)
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--blend", help=argparse.SUPPRESS)
    ap.add_argument("--tmp", help=argparse.SUPPRESS)
    return ap


def run_on_shot(script, shot, size, samples, *child_args, prefix="starbow-bench-"):
    """Build ``bench_defaults.py``'s shot ``shot`` (``size``, ``samples``) into a temporary
    folder and run ``python SCRIPT --blend SHOT.blend --tmp FOLDER CHILD_ARGS`` in a fresh
    process (the script's child: one Blender, a cold cache).  Returns its exit status."""
    sized = ("--single-size", "--single-samples") if shot == "single" else ("--size", "--samples")
    with tempfile.TemporaryDirectory(prefix=prefix) as d:
        bench = os.path.join(ROOT, "benchmarks", "bench_defaults.py")
        subprocess.run([sys.executable, bench, "--build", d, "--shots", shot,
                        sized[0], *map(str, size), sized[1], str(samples)], check=True,
                       capture_output=True)
        return subprocess.run([sys.executable, os.path.abspath(script), "--blend",
                               os.path.join(d, f"{shot}.blend"), "--tmp", d,
                               *child_args]).returncode


def script_args(argv=None):
    """A script's own arguments: those after ``--`` (``blender -P script -- ...``), else all
    but the script's name."""
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def emit_json(results, path=None):
    """Print ``results`` as JSON on stdout and, with ``path``, write it there too."""
    json.dump(results, sys.stdout, indent=2)
    print()
    if path:
        with open(path, "w") as f:
            json.dump(results, f, indent=2)
