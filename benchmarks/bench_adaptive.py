# SPDX-License-Identifier: GPL-3.0-or-later
"""Adaptive capture against the full capture: rendered pixels, time and accuracy.

Run: ``.venv/bin/python benchmarks/bench_adaptive.py [--size 320 180] [--samples 16]
[--accuracy-size 160 120] [--json OUT] [--quick] [--no-blender | --timing-only]
[--engine cycles|eevee]``.

1. **Pixels** (planning only, pure numpy): rendered capture pixels per output pixel,
   :attr:`CapturePlan.pixel_ratio`, over β ∈ {0, 0.6, 0.9, 0.99, 0.999} and views forward,
   sideways, backward, toward a pole and with the direction of motion just inside the frame's
   edge (motion along +X), for a 1920 × 1080 50 mm camera, the ``--size`` camera and a 360°
   output; with the tile count and the planning time.  The full capture at face size N = W
   renders 6 (N + 2)² pixels: 10.8× a 16:9 output's.
2. **Time** (Blender, ``--engine`` on the CPU, ``--samples``): one frame of the tunnel sample scene
   (16 mm, three bases) end to end through :func:`pipeline.render_frame` (capture with a cold
   cache, LUT, compositor, EXR), full capture at ``--face-size`` = the output width against
   adaptive, at several β and views; capture and frame seconds and their ratios.
3. **Accuracy**: an emissive world whose colour is a known function of direction (detail in
   every direction; ``tests/support/sky.py``'s sky), so the exact frame is known:

   * Blender (Cycles, 1 sample, a 0.01 px filter: every pixel is the field at its centre),
     end to end through the compositor lens at the ``--accuracy-size`` (35 mm): RMS and max
     error of full (face = width) and adaptive against the exact frame, and max |adaptive −
     full|;
   * numpy emulation of *filtered* renders (Blackman–Harris, 1.5 px, 4 × 4 sub-samples per
     pixel, in every render and in the reference: what a real camera's pixel sees): the same
     comparison where the reference is the properly filtered output pixel.
"""

import argparse
import json
import math
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, os.pardir)
sys.path.insert(0, os.path.join(ROOT, "tests"))  # the tests' support package

from starbow.addon.core import capture_plan as cp  # noqa: E402
from starbow.addon.core import optics  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
# the camera aiming, views and sky (detail in every direction) of the tests
from support.sky import MOTION, VIEWS, filtered_views, look_at  # noqa: E402
from support.sky import sky as field  # noqa: E402

BETAS = (0.0, 0.6, 0.9, 0.99, 0.999)

# --------------------------------------------------------------------------------------------
# 1. Pixels
# --------------------------------------------------------------------------------------------

def pixel_table(cam_kw, betas=BETAS, views=VIEWS):
    rows = {}
    for b in betas:
        for name, v in views.items():
            cam = CameraModel(rotation=look_at(v), **cam_kw)
            t0 = time.perf_counter()
            plan = cp.plan_capture(cam, b * MOTION)
            rows[(b, name)] = dict(ratio=plan.pixel_ratio, tiles=len(plan.tiles),
                                   seconds=time.perf_counter() - t0)
    return rows


def print_pixel_table(title, rows, out):
    views = list(dict.fromkeys(k[1] for k in rows))
    out(title)
    out(f"  {'β':>6} " + " ".join(f"{v:>16}" for v in views))
    for b in dict.fromkeys(k[0] for k in rows):
        cells = [f"{rows[(b, v)]['ratio']:5.2f}× {rows[(b, v)]['tiles']:3d} t "
                 f"{rows[(b, v)]['seconds']:4.1f}s" for v in views]
        out(f"  {b:>6} " + " ".join(f"{c:>16}" for c in cells))
    worst = max(r["ratio"] for r in rows.values())
    out(f"  worst {worst:.2f}×   (cells: pixel ratio, tiles, planning seconds)")


# --------------------------------------------------------------------------------------------
# 3b. Accuracy with filtered renders (numpy emulation)
# --------------------------------------------------------------------------------------------

def emulated_errors(cam, beta, n):
    ref, full, adaptive, plan = filtered_views(cam, beta, n)

    def rms(a):
        return float(np.sqrt(np.mean((a - ref) ** 2)))

    return dict(full=rms(full), adaptive=rms(adaptive), ratio=plan.pixel_ratio)


# --------------------------------------------------------------------------------------------
# Blender parts
# --------------------------------------------------------------------------------------------

def blender_accuracy(size, views, betas):
    import bpy  # noqa: F401
    import mathutils

    from starbow.addon.blender import pipeline
    from starbow.addon.core import exr
    from support import scenes

    w, h = size
    sc = scenes.field_world_scene(filter_width=0.01, samples=1)
    sc.world.cycles.sampling_method = "NONE"
    sc.camera.location = (0.0, 0.0, 0.0)
    sc.camera.data.lens = 35.0
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = w, h, 100
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        for b in betas:
            for name in views:
                sc.camera.matrix_world = mathutils.Matrix(
                    look_at(VIEWS[name]).tolist()).to_4x4()
                bpy.context.view_layer.update()
                model = pipeline.camera_bridge.camera_model(sc)
                exact = field(optics.obs_to_rest(model.world_directions(), b * MOTION))
                out = {}
                for mode in ("full", "adaptive"):
                    settings = pipeline.FrameSettings(
                        velocity=tuple(b * MOTION), capture=mode, effects="geometry",
                        samples=1, face_size=w if mode == "full" else None,
                        cache_dir=os.path.join(d, "cache"))
                    path = os.path.join(d, f"{mode}.exr")
                    pipeline.render_frame(sc, 1, path, settings)
                    ch, _ = exr.read_exr(path)
                    out[mode] = np.stack([ch[c] for c in "RGB"], axis=-1).astype(np.float64)
                e = {m: out[m] - exact for m in out}
                rows[(b, name)] = dict(
                    full_rms=float(np.sqrt(np.mean(e["full"] ** 2))),
                    full_max=float(np.abs(e["full"]).max()),
                    adaptive_rms=float(np.sqrt(np.mean(e["adaptive"] ** 2))),
                    adaptive_max=float(np.abs(e["adaptive"]).max()),
                    diff_max=float(np.abs(out["adaptive"] - out["full"]).max()))
    return rows


def blender_timing(size, samples, cases, engine="CYCLES"):
    import bpy
    import importlib.util

    from starbow.addon.blender import pipeline

    spec = importlib.util.spec_from_file_location(
        "starbow_sample_tunnel", os.path.join(ROOT, "sample_scenes", "tunnel.py"))
    tunnel = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tunnel)
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        sc = tunnel.build(resolution=tuple(size), samples=samples)
        sc.render.engine = engine
        sc.eevee.taa_render_samples = samples
        base = sc.camera.matrix_world.copy()
        for k, (b, view) in enumerate(cases):
            import mathutils

            # the tunnel runs along +Y: forward looks down it, sideways at a wall, backward
            # out of its mouth
            yaw = {"forward": 0.0, "sideways": -math.pi / 2, "backward": math.pi}[view]
            sc.camera.matrix_world = mathutils.Matrix.Rotation(yaw, 4, "Z") @ base
            bpy.context.view_layer.update()
            res = {}
            for mode in ("full", "adaptive"):
                settings = pipeline.FrameSettings(
                    velocity=(0.0, b, 0.0), capture=mode, samples=samples,
                    face_size=size[0] if mode == "full" else None,
                    cache_dir=os.path.join(d, f"cache{k}{mode}"))
                t0 = time.perf_counter()
                r = pipeline.render_frame(sc, 1, os.path.join(d, f"{mode}.exr"), settings)
                res[mode] = dict(capture=r.timings["capture"], total=time.perf_counter() - t0)
            rows[(b, view)] = res
            sc.camera.matrix_world = base
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, nargs=2, default=[320, 180])
    ap.add_argument("--accuracy-size", type=int, nargs=2, default=[160, 120])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer cases")
    ap.add_argument("--no-blender", action="store_true")
    ap.add_argument("--engine", choices=("cycles", "eevee"), default="cycles",
                    help="engine of the timing part (Eevee: the adaptive capture may choose "
                         "six faces)")
    ap.add_argument("--timing-only", action="store_true")
    args = ap.parse_args()
    lines = []
    out = lines.append  # Blender logs every render: print the tables at the end
    results = {}

    if not args.timing_only:
        # 1. pixels
        for title, kw in (("1920 × 1080, 50 mm", dict(width=1920, height=1080, lens=50.0)),
                          (f"{args.size[0]} × {args.size[1]}, 16 mm (the tunnel's lens)",
                           dict(width=args.size[0], height=args.size[1], lens=16.0)),
                          ("360° 1024 × 512", dict(width=1024, height=512,
                                                    projection="EQUIRECT"))):
            if args.quick and "1920" in title:
                continue
            rows = pixel_table(kw)
            print_pixel_table(f"Rendered capture pixels per output pixel — {title} "
                              "(full at face = width: "
                              f"{6 * (kw['width'] + 2) ** 2 / (kw['width'] * kw['height']):.1f}×)",
                              rows, out)
            out("")
            results[f"pixels {title}"] = {f"{b} {v}": r for (b, v), r in rows.items()}

        # 3b. accuracy, emulated filtered renders
        w, h = args.accuracy_size
        betas = (0.0, 0.6, 0.9, 0.99) if args.quick else (0.0, 0.6, 0.9, 0.99, 0.999)
        views = ("forward", "sideways", "backward", "pole")
        out(f"Accuracy, numpy-emulated renders with a 1.5 px Blackman-Harris filter, {w} × {h} "
            "35 mm, RMS against the filtered exact frame:  full (face = width) | adaptive")
        emu = {}
        for b in betas:
            cells = []
            for v in views:
                cam = CameraModel(w, h, lens=35.0, rotation=look_at(VIEWS[v]))
                e = emulated_errors(cam, b * MOTION, w)
                emu[f"{b} {v}"] = e
                cells.append(f"{v} {e['full']:.5f} | {e['adaptive']:.5f}")
            out(f"  β = {b:<5}  " + "   ".join(cells))
        results["accuracy emulated filtered"] = emu
        out("")

    if not (args.no_blender or args.timing_only):
        rows = blender_accuracy((w, h), views, betas)
        out(f"Accuracy, Blender end to end (Cycles, point samples), {w} × {h} 35 mm: "
            "RMS / max error against the exact frame, and max |adaptive − full|")
        out(f"  {'β':>6} {'view':<9} {'full rms':>9} {'full max':>9} {'adapt rms':>9} "
            f"{'adapt max':>9} {'|a−f| max':>9}")
        for (b, v), r in rows.items():
            out(f"  {b:>6} {v:<9} {r['full_rms']:9.5f} {r['full_max']:9.5f} "
                f"{r['adaptive_rms']:9.5f} {r['adaptive_max']:9.5f} {r['diff_max']:9.5f}")
        results["accuracy blender point"] = {f"{b} {v}": r for (b, v), r in rows.items()}
        out("")

    if not args.no_blender:
        cases = [(0.0, "forward"), (0.6, "forward"), (0.9, "forward"), (0.99, "forward"),
                 (0.9, "sideways"), (0.9, "backward")]
        if args.quick:
            cases = cases[:1] + cases[2:3]
        engine = {"cycles": "CYCLES", "eevee": "BLENDER_EEVEE"}[args.engine]
        rows = blender_timing(args.size, args.samples, cases, engine)
        out(f"Time, tunnel scene {args.size[0]} × {args.size[1]} 16 mm, {args.engine} CPU "
            f"{args.samples} spp, {os.cpu_count()} cores, cold cache, one frame end to end "
            f"(full: face {args.size[0]}):")
        out(f"  {'β':>6} {'view':<9} {'full capture':>12} {'adaptive':>9} {'ratio':>6}   "
            f"{'full frame':>10} {'adaptive':>9} {'ratio':>6}")
        for (b, v), r in rows.items():
            f, a = r["full"], r["adaptive"]
            out(f"  {b:>6} {v:<9} {f['capture']:12.2f} {a['capture']:9.2f} "
                f"{a['capture'] / f['capture']:6.2f}   {f['total']:10.2f} {a['total']:9.2f} "
                f"{a['total'] / f['total']:6.2f}")
        results["time"] = {f"{b} {v}": r for (b, v), r in rows.items()}

    sys.stdout.write("\n".join(lines) + "\n")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
