# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibrate the shot planner's cost model (``addon/core/shot_plan.py``, :class:`CostModel`).

On one of ``benchmarks/bench_defaults.py``'s shots (an artist's lit scene, Cycles), in one
process: render calls of several sizes (the per-call cost and the cost per pixel-sample), full
captures at two face sizes (the map's cost per texel beyond its renders), a direct frame (its
fixed cost beyond the render) and frames composited from a cached map (the lens's fixed cost,
per output pixel and per map texel).  Times are CPU seconds over the cores in use, so a busy
machine gives the figures of an idle one (Blender renders on every core); each measurement is
the median of ``--repeats``.  Prints the fitted constants next to the model's.

Run: ``.venv/bin/python benchmarks/calibrate_shot_plan.py [--size 256 144] [--samples 16]``
"""

from __future__ import annotations

import os
import statistics
import sys
import time

from _util import cpu_seconds, run_on_shot, shot_parser


def measure(fn, repeats, cores):
    """Median over ``repeats`` of CPU seconds / cores (and the wall seconds)."""
    out, wall = [], []
    for _ in range(repeats):
        c0, t0 = cpu_seconds(), time.perf_counter()
        fn()
        out.append((cpu_seconds() - c0) / cores)
        wall.append(time.perf_counter() - t0)
    return statistics.median(out), statistics.median(wall)


def child(args):
    import bpy
    import numpy as np

    from starbow.addon.app.session import open_blend
    from starbow.addon.blender import capture, pipeline
    from starbow.addon.core import shot_plan
    from starbow.addon.core.settings import FrameSettings

    cores = os.cpu_count() or 1
    scene = open_blend(args.blend)
    w, h = scene.render.resolution_x, scene.render.resolution_y
    spp = args.samples
    scene.cycles.samples = spp
    d = args.tmp
    rows = {}

    def render_at(n):
        def run():
            scene.render.resolution_x = scene.render.resolution_y = n
            scene.render.filepath = os.path.join(d, "r.png")
            bpy.ops.render.render(write_still=True)
        return run

    sizes = (16, 128, 256)
    for n in sizes:
        rows[f"render {n}²"] = measure(render_at(n), args.repeats, cores)
    scene.render.resolution_x, scene.render.resolution_y = w, h
    px = np.array([n * n * spp for n in sizes], float)
    t = np.array([rows[f"render {n}²"][0] for n in sizes])
    call_s, per_px = np.polyfit(px, t, 1)[::-1]
    rows["(fit) call"], rows["(fit) pixel_sample"] = (call_s, None), (per_px, None)

    faces = {}
    for n in (128, 256):
        def cap(n=n):
            capture.capture_radiance_map(scene, face_size=n, samples=spp)
        faces[n] = measure(cap, args.repeats, cores)
        rows[f"full capture {n}"] = faces[n]
    # the capture beyond its six renders: per map texel (8 N²)
    extra = [faces[n][0] - 6 * (call_s + (n + 2) ** 2 * spp * per_px) for n in (128, 256)]
    rows["(fit) map_texel"] = (max(0.0, (extra[1] - extra[0]) / (8 * (256 ** 2 - 128 ** 2))),
                               None)

    out = os.path.join(d, "f.png")
    direct = FrameSettings(method="direct", samples=spp)
    rows["direct frame"] = measure(lambda: pipeline.render_frame(scene, 1, out, direct),
                                   args.repeats, cores)
    view = call_s + w * h * spp * per_px
    for n in (128, 256):
        st = FrameSettings(method="cubemap", face_size=n, samples=spp, cache_dir=d)
        pipeline.render_frame(scene, 1, out, st)  # fills the cache
        rows[f"map frame {n}"] = measure(lambda st=st: pipeline.render_frame(scene, 1, out, st),
                                         args.repeats, cores)
    m128, m256 = rows["map frame 128"][0], rows["map frame 256"][0]
    texel = max(0.0, (m256 - m128) / (8 * (256 ** 2 - 128 ** 2)))
    rows["(fit) composite_texel"] = (texel, None)
    rows["(fit) composite + composite_pixel·W·H"] = (m128 - 8 * 128 ** 2 * texel, None)
    rows["(fit) direct_frame + composite"] = (rows["direct frame"][0] - view, None)
    model = shot_plan.COSTS
    print(f"{w}×{h}, {spp} spp, {cores} cores; seconds (CPU / cores, wall)")
    for k, (a, b) in rows.items():
        print(f"  {k:40s} {a:10.4g}" + (f"   wall {b:8.3f}" if b is not None else ""))
    print("the model's:", model)


def main(argv=None):
    args = shot_parser(__doc__.splitlines()[0], size=(256, 144), samples=16).parse_args(argv)
    if args.blend:
        child(args)
        return 0
    return run_on_shot(__file__, "rest", args.size, args.samples, "--samples",
                       str(args.samples), "--repeats", str(args.repeats),
                       prefix="starbow-calibrate-")


if __name__ == "__main__":
    sys.exit(main())
