"""Extra cost of splitting a material that mixes blackbody emissions in an Eevee capture.

Run: ``PYTHONPATH=<parent of starbow> .venv/bin/python benchmarks/bench_eevee_mixed.py
[--face 32] [--samples 2] [--repeats 3]``.

Scene: the Eevee mixed sphere of tests/test_spectral_separation.py (radius 20 around the camera,
``tests/support/spectral_scenes.py``; above latitude −30° one material mixing 3 500 K and
10 000 K emission by a Mix Shader with a position-driven factor, below it a plain 5 900 K
emission).  The cube capture of that scene is
timed against the same scene with the mixed material's 10 000 K branch replaced by 3 500 K (a
material that mixes nothing: no extra renders), side by side in one run: median wall time of
``--repeats`` captures after a warm-up, the render time among it, and their ratios.  A mixed
material costs its bases' count of extra renders per view (:class:`.EeveeBasisRenders`).
Measured (this machine, 2 loaded cores, defaults): 3.18× in 5.0.1 (33.5 s vs 10.5 s), 3.50× in
5.3.1 (40.1 s vs 11.5 s); all of it render time.
"""

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, os.pardir, "tests"))  # the tests' support package

import bpy  # noqa: E402

from starbow.addon.blender import capture  # noqa: E402
from support.spectral_scenes import eevee_mixed_scene  # noqa: E402


def timed(sc, face, samples, repeats):
    capture.capture_radiance_map(sc, face_size=face, samples=samples)  # warm-up
    total, render = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rm = capture.capture_radiance_map(sc, face_size=face, samples=samples)
        total.append(time.perf_counter() - t0)
        render.append(rm.info["timings"]["render"])
    return statistics.median(total), statistics.median(render), rm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--face", type=int, default=32)
    ap.add_argument("--samples", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    sc, _ = eevee_mixed_scene()
    sc.frame_set(1)
    mixed = timed(sc, a.face, a.samples, a.repeats)
    bb = bpy.data.materials["mix_3500_10000"].node_tree.nodes
    hot = next(n for n in bb if n.bl_idname == "ShaderNodeBlackbody"
               and n.inputs[0].default_value == 10000.0)
    hot.inputs[0].default_value = 3500.0
    plain = timed(sc, a.face, a.samples, a.repeats)
    print(f"Eevee cube capture, {a.face}-px faces, {a.samples} spp, medians of {a.repeats}")
    print(f"  mixed material : total {mixed[0]:.2f} s, render {mixed[1]:.2f} s, "
          f"bases {mixed[2].temperatures}")
    print(f"  not mixed      : total {plain[0]:.2f} s, render {plain[1]:.2f} s, "
          f"bases {plain[2].temperatures}")
    print(f"  ratio          : total {mixed[0] / plain[0]:.2f}x, "
          f"render {mixed[1] / plain[1]:.2f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
