# SPDX-License-Identifier: GPL-3.0-or-later
"""Chunked tasks: the per-frame cost of ``starbow render --frames 1-N`` in one process against
one process per frame (``--frame f``, N processes), on the tiny test scenes (32×24 px, Cycles,
16-px faces, 1 sample: the figures are dominated by the fixed costs a chunk saves).

* ``anim.blend`` (a box moving through the view: every frame is captured);
* ``sky.blend`` (nothing animated: in one process the first frame's full map serves the chunk).

The disk cache is emptied before every process (one process per frame) and before every chunk
run, so no run reuses another's maps.  Prints medians (seconds per frame).

Run: ``.venv/bin/python benchmarks/bench_chunks.py [--frames 24] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def starbow(*args):
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "starbow.addon.app.cli", "render", *map(str, args),
                        "--face-size", "16", "--samples", "1"], capture_output=True, text=True)
    if p.returncode:
        sys.exit(f"starbow failed: {p.stderr[-2000:]}")
    return time.perf_counter() - t0, p.stderr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.frames
    with tempfile.TemporaryDirectory(prefix="starbow-bench-chunks-") as d:
        subprocess.run([sys.executable, os.path.join(ROOT, "tests/helpers/make_farm_scene.py"), d],
                       check=True, capture_output=True)
        print(f"{n} frames, 32×24 px, 16-px faces, 1 sample; seconds per frame (medians)")
        for scene in ("anim", "sky"):
            blend = os.path.join(d, f"{scene}.blend")
            cache = os.path.join(d, "starbow_cache")
            out = os.path.join(d, "out", scene)
            single = []
            for f in range(1, n + 1):
                shutil.rmtree(cache, ignore_errors=True)
                single.append(starbow(blend, "--frame", f, "--output",
                                      os.path.join(out, "single_####.png"))[0])
            chunk, hits = [], 0
            for _ in range(args.repeats):
                shutil.rmtree(cache, ignore_errors=True)
                t, log = starbow(blend, "--frames", f"1-{n}", "--output",
                                 os.path.join(out, "chunk_####.png"))
                chunk.append(t / n)
                hits = log.count("cached map")
            s, c = statistics.median(single), statistics.median(chunk)
            print(f"{scene:5s}  one process per frame {s:6.3f}  one process for 1-{n} {c:6.3f}  "
                  f"saving {s - c:6.3f} s/frame ({100 * (s - c) / s:4.1f} %), "
                  f"{hits}/{n} frames from the chunk's cached map")
    return 0


if __name__ == "__main__":
    sys.exit(main())
