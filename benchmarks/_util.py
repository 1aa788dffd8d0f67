"""Small helpers shared by the benchmark scripts (not part of the extension)."""

import statistics
import time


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
