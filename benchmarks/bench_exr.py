# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark Starbow's pure-Python EXR I/O against the OpenEXR package.

A 4096x2048 radiance map with 12 float channels (e.g. four RGB basis passes), ZIP compression.
Prints the median wall-clock write and read time of each implementation, and the CPU time
summed over all threads (a figure that other load on the machine disturbs less).

Run::

    .venv/bin/python benchmarks/bench_exr.py [--repeat 5] [--width 4096] [--height 2048]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

from starbow.addon.core import exr


def make_channels(width: int, height: int, n_channels: int = 12) -> dict[str, np.ndarray]:
    """Smooth, HDR-ish content with 1 % noise, like a rendered radiance map."""
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    u, v = x / width, y / height
    out = {}
    passes = ["T3000", "T5000", "T7000", "T9000"]
    for i in range(n_channels):
        p, c = passes[(i // 3) % len(passes)], "RGB"[i % 3]
        base = (1.5 + np.sin(6.28 * (u * (i + 1)) + v * 3.0)) * np.exp(2.0 * v - 1.0)
        noise = rng.standard_normal((height, width), dtype=np.float32) * 0.01
        out[f"Starbow.{p}.{c}"] = (base * (1.0 + noise)).astype(np.float32)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=4096)
    ap.add_argument("--height", type=int, default=2048)
    ap.add_argument("--channels", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    try:
        import OpenEXR
    except ImportError:
        OpenEXR = None

    chans = make_channels(args.width, args.height, args.channels)
    mb = sum(a.nbytes for a in chans.values()) / 2**20
    print(f"{args.width}x{args.height}, {len(chans)} float channels ({mb:.0f} MiB raw), zip, "
          f"median of {args.repeat} (runs interleaved), {os.cpu_count()} CPUs")

    with tempfile.TemporaryDirectory() as tmp:
        ours = os.path.join(tmp, "ours.exr")
        ref = os.path.join(tmp, "ref.exr")
        cases = {
            "write ours": lambda: exr.write_exr(ours, chans, compression="zip"),
            "write ours (fsync=False)": lambda: exr.write_exr(ours, chans, compression="zip",
                                                              fsync=False),
            "read ours": lambda: exr.read_exr(ours),
        }
        if OpenEXR is not None:
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

            def ref_write():
                OpenEXR.File(header, dict(chans)).write(ref)

            def ref_read():
                with OpenEXR.File(ref, separate_channels=True) as f:
                    return {k: c.pixels for k, c in f.channels().items()}

            cases["write OpenEXR"] = ref_write
            cases["read OpenEXR"] = ref_read
            cases["read ours, OpenEXR's file"] = lambda: exr.read_exr(ref)

        times: dict[str, list[float]] = {k: [] for k in cases}
        cpu: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(args.repeat):
            for label, fn in cases.items():
                c0 = time.process_time()
                t0 = time.perf_counter()
                fn()
                times[label].append(time.perf_counter() - t0)
                cpu[label].append(time.process_time() - c0)
        sizes = {"write ours": os.path.getsize(ours)}
        if OpenEXR is not None:
            sizes["write OpenEXR"] = os.path.getsize(ref)
        for label, ts in times.items():
            extra = f"  file {sizes[label] / 2**20:6.1f} MiB" if label in sizes else ""
            print(f"  {label:28s} {statistics.median(ts) * 1000:8.0f} ms wall "
                  f"{statistics.median(cpu[label]) * 1000:8.0f} ms CPU (all threads){extra}")


if __name__ == "__main__":
    main()
