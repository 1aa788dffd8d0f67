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
