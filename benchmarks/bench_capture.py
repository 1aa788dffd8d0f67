"""Time the radiance-map capture: six cube faces vs one Cycles equirectangular panorama.

Run: ``.venv/bin/python benchmarks/bench_capture.py [--sizes 64 128 256] [--samples 16]
[--repeats 3]``.

Scene: three emissive spheres (3000 K, 9000 K, RGB), a diffuse floor, a 2000 K point light and
a dim world (four basis channels through Cycles light groups), Cycles on the CPU.  Both methods
give a ``4N × 2N`` map (the same angular resolution at the equator) at the same samples per
pixel; the cube renders ``6 (N+2)²`` pixels, the panorama ``8 N²``.  Stages: render (the
render calls), read (EXR decode), stitch (cube → equirect), split (basis closure) and write
(saving the map).  Quality at equal samples: the error against the analytic map of a world
whose colour is a known function of direction (``tests/support/sky.py``'s ``sky``).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, os.pardir, "tests"))  # the tests' support package

import bpy  # noqa: E402,F401  (first: the Blender glue's bmesh and mathutils need it)

from starbow.addon.blender import capture  # noqa: E402
from starbow.addon.core import sphere  # noqa: E402
from support import scenes  # noqa: E402  (scene builders)
from support.sky import sky as field  # noqa: E402

STAGES = ("render", "read", "stitch", "split", "write")


def run(sc, n, method, samples, repeats):
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeats + 1):  # the first run warms up (kernels, shaders)
            rm = capture.capture_radiance_map(sc, face_size=n, method=method, samples=samples)
            t = dict(rm.info["timings"])
            t0 = time.perf_counter()
            rm.save(os.path.join(d, "map.exr"))
            t["write"] = time.perf_counter() - t0
            t["total"] += t["write"]
            if k:
                rows.append(t)
    return {key: statistics.median(r[key] for r in rows) for key in rows[0]}


def quality(n, samples):
    out = {}
    for method in ("cube", "equirect"):
        sc = scenes.field_world_scene(filter_width=1.5, samples=samples)
        rm = capture.capture_radiance_map(sc, face_size=n, method=method, samples=samples)
        err = rm.combined - field(sphere.equirect_directions(rm.width, rm.height))
        out[method] = (float(np.sqrt((err ** 2).mean())), float(np.abs(err).max()))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    lines = []
    print = lines.append  # noqa: A001  (Blender logs each render; print the tables at the end)

    print(f"Cycles CPU, {os.cpu_count()} cores, {args.samples} samples/pixel, "
          f"median of {args.repeats} (after 1 warm-up); seconds")
    head = f"{'N':>5} {'method':<9} {'map':>10} {'pixels':>8} " + " ".join(
        f"{s:>7}" for s in STAGES) + f" {'total':>7}"
    print(head)
    print("-" * len(head))
    for n in args.sizes:
        for method in ("cube", "equirect"):
            sc = scenes.emitters_scene(samples=args.samples)
            t = run(sc, n, method, args.samples, args.repeats)
            px = 6 * (n + 2) ** 2 if method == "cube" else 8 * n * n
            print(f"{n:>5} {method:<9} {f'{4 * n}x{2 * n}':>10} {px:>8} " + " ".join(
                f"{t[s]:7.3f}" for s in STAGES) + f" {t['total']:7.3f}")

    n = args.sizes[0]
    print("")
    print(f"Cycles persistent data, cube N={n}: render seconds (emitter scene; world scene)")
    for flag in (True, False):
        capture.USE_PERSISTENT_DATA = flag
        a = run(scenes.emitters_scene(samples=args.samples), n, "cube", args.samples,
                args.repeats)["render"]
        b = run(scenes.field_world_scene(1.5, args.samples), n, "cube", args.samples,
                args.repeats)["render"]
        print(f"  use_persistent_data={flag!s:<5}  {a:7.3f}  {b:7.3f}")
    capture.USE_PERSISTENT_DATA = True

    print("")
    print(f"Accuracy at equal samples ({args.samples}), analytic world field, filter 1.5 px:"
          " RMS / max error")
    for n in args.sizes:
        q = quality(n, args.samples)
        print(f"  N={n:<4} cube {q['cube'][0]:.5f} / {q['cube'][1]:.4f}    "
              f"equirect {q['equirect'][0]:.5f} / {q['equirect'][1]:.4f}")
    sys.stdout.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
