# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the adaptive capture's time goes, against the direct method, on an artist's shot.

``benchmarks/bench_defaults.py``'s ``single`` shot (a lit scene, Cycles, β = 0.9 along a
50 mm view) rendered in one process, cold cache, ``--repeats`` times each, alternating: the
direct method and the adaptive capture.  For the adaptive one the stages are timed apart: the
plan (pure numpy, :func:`..core.capture_plan.plan_capture`), the tile renders (with a fit of
per-call overhead against pixels), reading the tiles' passes, resampling them into the map,
the basis split, writing the map to the cache, and the compositor lens; for the direct
method, its render and composite.  Prints medians.

Run: ``.venv/bin/python benchmarks/bench_adaptive_breakdown.py [--size 480 270]
[--samples 32] [--repeats 3] [--beta 0.9]``
"""

from __future__ import annotations

import os
import statistics
import sys
import time

from _util import run_on_shot, shot_parser


def child(args):
    import numpy as np

    from starbow.addon.app.session import open_blend
    from starbow.addon.blender import adaptive, capture, frame, pipeline
    from starbow.addon.core import capture_plan
    from starbow.addon.core.settings import FrameSettings

    scene = open_blend(args.blend)
    scene.camera.starbow.speed = args.beta
    calls = []
    render_still = capture.render_still

    def timed(sc, vl, path):
        t0 = time.perf_counter()
        render_still(sc, vl, path)
        calls.append((sc.render.resolution_x * sc.render.resolution_y,
                      time.perf_counter() - t0))

    capture.render_still = timed
    plan_time = []
    plan_capture = capture_plan.plan_capture

    def timed_plan(*a, **kw):
        t0 = time.perf_counter()
        p = plan_capture(*a, **kw)
        plan_time.append(time.perf_counter() - t0)
        return p

    capture_plan.plan_capture = timed_plan
    rows = {}

    def add(k, v):
        rows.setdefault(k, []).append(v)

    for r in range(args.repeats):
        out = os.path.join(args.tmp, "d.png")
        res = pipeline.render_frame(scene, 1, out, FrameSettings(method="direct"))
        add("direct: total", res.timings["total"])
        add("direct: render", res.timings["render"])
        add("direct: composite + write", res.timings.get("composite", 0.0)
            + res.timings.get("write", 0.0))
        calls.clear()
        plan_time.clear()
        st = FrameSettings(capture="adaptive", cache_dir=os.path.join(args.tmp, f"c{r}"))
        t0 = time.perf_counter()
        ctx = frame.frame_context(scene, 1, st)
        rmap, _ = pipeline.capture_map(ctx, st)
        t_capture = time.perf_counter() - t0
        planned = sum(plan_time)
        plan_time.clear()
        res = pipeline.render_frame(scene, 1, out, st)  # from the cache (its key: the plan)
        tim = rmap.info["timings"]
        add("adaptive: capture (all)", t_capture)
        add("adaptive: plan", planned)
        add("adaptive: tile renders", tim["render"])
        add("adaptive: read passes", tim["read"])
        add("adaptive: resample (stitch)", tim["stitch"])
        add("adaptive: split", tim["split"])
        add("adaptive: map write, key, rest", t_capture - planned - tim["total"])
        add("adaptive: frame from the cached map", res.timings["total"])
        add("adaptive:   of which the plan again", sum(plan_time))
        px = np.array([p for p, _ in calls], float)
        t = np.array([s for _, s in calls])
        fit = np.polyfit(px, t, 1) if len(calls) > 2 else (0.0, 0.0)
        add("adaptive: per-call overhead (fit)", float(fit[1]))
        add("adaptive: tiles", len(calls))
        add("adaptive: pixel ratio", rmap.info["pixel_ratio"])
    print(f"{scene.render.resolution_x}×{scene.render.resolution_y}, "
          f"{scene.cycles.samples} spp, β = {args.beta} along the view; medians of "
          f"{args.repeats} (seconds unless stated)")
    for k, v in rows.items():
        print(f"  {k:42s} {statistics.median(v):9.3f}")


def main(argv=None):
    ap = shot_parser(__doc__.splitlines()[0], size=(480, 270), samples=32)
    ap.add_argument("--beta", type=float, default=0.9)
    args = ap.parse_args(argv)
    if args.blend:
        child(args)
        return 0
    return run_on_shot(__file__, "single", args.size, args.samples, "--repeats",
                       str(args.repeats), "--beta", str(args.beta),
                       prefix="starbow-adaptive-breakdown-")


if __name__ == "__main__":
    sys.exit(main())
