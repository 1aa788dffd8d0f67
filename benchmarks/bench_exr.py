# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark Starbow's EXR I/O (:mod:`starbow.addon.core.exr`, over the OpenEXR package).

Three images, all float32: a capture face (1024x1024, 16 channels: four RGBA passes, the size of
what Blender writes per cube face), a full cache map (4096x2048, 12 channels: four RGB basis
passes) and a small cache map (512x256, 12 channels).  Content: smooth HDR-ish ramps with 1 %
noise, like a rendered radiance map.  For each lossless compression it prints the median
wall-clock time of ``write_exr`` (atomic, with fsync) and ``read_exr`` and the file size.

``--old FILE`` also times another implementation of the same two functions, e.g. the
hand-written codec Starbow used before it moved to the OpenEXR package::

    git show 4528f34:addon/core/exr.py > /tmp/old_exr.py
    .venv/bin/python benchmarks/bench_exr.py --old /tmp/old_exr.py [--repeat 3]

(it wrote NONE, ZIPS and ZIP and read NONE, RLE, ZIPS and ZIP; other cells stay empty).

The synthetic noise is close to incompressible, which flatters NONE; ``--file MAP.exr`` adds a
real file (e.g. a radiance map from ``//starbow_cache/``), re-encoded with each compression.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from starbow.addon.core import exr

IMAGES = {  # name -> (width, height, channel names)
    "capture face 1024x1024x16": (1024, 1024, [f"ViewLayer.{p}.{c}" for p in
                                               ("Combined", "T3000", "T6000", "T9000")
                                               for c in "RGBA"]),
    "cache map 4096x2048x12": (4096, 2048, [f"Starbow.{p}.{c}" for p in
                                            ("T3000", "T5000", "T7000", "T9000") for c in "RGB"]),
    "cache map 512x256x12": (512, 256, [f"Starbow.{p}.{c}" for p in
                                        ("T3000", "T5000", "T7000", "T9000") for c in "RGB"]),
}
COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "zstd")
OLD_WRITES = ("none", "zips", "zip")
OLD_READS = ("none", "rle", "zips", "zip")


def make_channels(width: int, height: int, names: list[str]) -> dict[str, np.ndarray]:
    """Smooth, HDR-ish content with 1 % noise, like a rendered radiance map."""
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    u, v = x / width, y / height
    out = {}
    for i, name in enumerate(names):
        base = (1.5 + np.sin(6.28 * (u * (i + 1)) + v * 3.0)) * np.exp(2.0 * v - 1.0)
        if name.endswith(".A"):
            base = np.ones_like(base)
        noise = rng.standard_normal((height, width), dtype=np.float32) * 0.01
        out[name] = (base * (1.0 + noise)).astype(np.float32)
    return out


def load_module(path: str):
    spec = importlib.util.spec_from_file_location("old_exr", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def timed(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--old", help="another exr.py to compare (e.g. the hand-written codec)")
    ap.add_argument("--images", default=",".join(IMAGES),
                    help="comma-separated subset of: " + ", ".join(IMAGES))
    ap.add_argument("--compressions", default=",".join(COMPRESSIONS))
    ap.add_argument("--file", action="append", default=[],
                    help="also re-encode this EXR's channels (float32); may be repeated")
    args = ap.parse_args()
    old = load_module(args.old) if args.old else None
    comps = args.compressions.split(",")
    print(f"median of {args.repeat}, {os.cpu_count()} CPUs; times in ms, sizes in MiB; "
          "write = atomic write_exr with fsync; 'old' = " + (args.old or "not run"))
    print()
    print("| image | compression | size | old size | write | old write | read | old read |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    images = [(label, None) for label in args.images.split(",") if label] + [
        (os.path.basename(f), f) for f in args.file]
    with tempfile.TemporaryDirectory() as tmp:
        for label, source in images:
            if source is None:
                chans = make_channels(*IMAGES[label])
            else:
                chans, _ = exr.read_exr(source)
                h, w = next(iter(chans.values())).shape
                label = f"{label} {w}x{h}x{len(chans)}"
            for comp in comps:
                new_path = os.path.join(tmp, f"new_{comp}.exr")
                old_path = os.path.join(tmp, f"old_{comp}.exr")
                w_new = timed(lambda: exr.write_exr(new_path, chans, compression=comp),
                              args.repeat)
                r_new = timed(lambda: exr.read_exr(new_path), args.repeat)
                got, _ = exr.read_exr(new_path)
                assert all(np.array_equal(got[k], chans[k]) for k in chans), "not lossless"
                cells = [f"{os.path.getsize(new_path) / 2**20:.1f}", "", f"{w_new * 1e3:.0f}",
                         "", f"{r_new * 1e3:.0f}", ""]
                if old is not None and comp in OLD_WRITES:
                    w_old = timed(lambda: old.write_exr(old_path, chans, compression=comp),
                                  args.repeat)
                    cells[1] = f"{os.path.getsize(old_path) / 2**20:.1f}"
                    cells[3] = f"{w_old * 1e3:.0f}"
                if old is not None and comp in OLD_READS:
                    # the old reader on the file the new writer made (same bytes for everyone)
                    cells[5] = f"{timed(lambda: old.read_exr(new_path), args.repeat) * 1e3:.0f}"
                print(f"| {label} | {comp.upper()} | " + " | ".join(cells) + " |", flush=True)
                for p in (new_path, old_path):
                    if os.path.exists(p):
                        os.unlink(p)


if __name__ == "__main__":
    main()
