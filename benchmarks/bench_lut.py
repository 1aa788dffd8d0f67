"""Time building the Doppler LUT for 3 basis temperatures at DEFAULT_SIZE.

Prints the median of 20 builds (after one warm-up build that loads the CMF table).  The aim
is <= 50 ms on a 2-core CPU.  Run from the repository root::

    .venv/bin/python benchmarks/bench_lut.py [--repeats 20] [--size N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from starbow.addon.core import lut

TEMPERATURES = (1500.0, 5800.0, 20000.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--size", type=int, default=lut.DEFAULT_SIZE)
    args = ap.parse_args()

    lut.build_lut(TEMPERATURES, size=args.size)  # warm-up: CMF table, caches
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        lut.build_lut(TEMPERATURES, size=args.size)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times) * 1e3
    print(
        f"build_lut({len(TEMPERATURES)} temperatures, size={args.size}): median {med:.1f} ms "
        f"of {args.repeats} (min {min(times) * 1e3:.1f}, max {max(times) * 1e3:.1f}); "
        f"{os.cpu_count()} CPUs; aim <= 50 ms: {'ok' if med <= 50 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
