# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark the live preview (``addon/blender/live.py``) on the fly-through scene.

1. **Camera move → updated preview**: Live on, the frame stepped by one (the fly-through's
   camera moves every frame), then :meth:`LiveSession.tick` until the new map is written and
   the compositor's map image re-pointed (six cube faces at the preview's face size and
   samples, stitch, split, atomic write, reload).  The viewport compositor's redraw is not
   included (no window here); one compositor-only F12 of the preview (``composite``) is
   timed separately.  Per engine (Cycles, Eevee), medians over ``--moves`` frames.
2. **Playback from a filled cache**: Preview Range fills ``--playback-frames`` frames
   (``--playback-face`` px faces), then every frame is shown as playback shows it: a frame
   change (the frame-change handler points the map node at the frame's map image, loaded
   the first time it is shown) plus one compositor-only render (F12 of the Starbow
   compositor: the scene is not rendered), three times round the range.  Frames per second
   = 1 / the median frame time of the second and third rounds (the first, decoding each map
   file once, is reported apart), at 640×360 and 1920×1080, with the process's CPU seconds a
   frame (both compositor threads: on a loaded machine the wall time is mostly waiting).

Run:  ``.venv/bin/python benchmarks/bench_live.py [--engines CYCLES BLENDER_EEVEE]
[--samples 4] [--moves 3] [--face 0] [--playback-frames 8] [--playback-face 256]
[--skip-moves]``
(``--face 0``: the preview's automatic face size).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import tempfile
import time

import bpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import starbow  # noqa: E402
from _util import cpu_seconds  # noqa: E402
from starbow.addon.blender import live  # noqa: E402


def load_flythrough():
    spec = importlib.util.spec_from_file_location(
        "starbow_sample_flythrough", os.path.join(ROOT, "sample_scenes", "flythrough.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def compositor_frame(scene):
    t0 = time.perf_counter()
    res = bpy.ops.render.render(scene=scene.name)
    assert "FINISHED" in res, res
    return time.perf_counter() - t0


def fresh(fly, folder, engine, samples, width, height):
    path = os.path.join(folder, f"fly_{engine}.blend")
    fly.build(path, resolution=(width, height), samples=samples)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    scene.render.engine = engine
    scene.render.compositor_device = "CPU"
    live.clear_index()
    return scene, scene.camera


def bench_moves(fly, folder, engine, args):
    scene, cam = fresh(fly, folder, engine, args.samples, 640, 360)
    cam.starbow.live_face_size = args.face
    cam.starbow.live_samples = args.samples
    scene.frame_set(20)
    cam.starbow.live = True
    s = live.session_for(scene)
    while s.tick() not in ("done", "cached"):  # the first map (set-up of the tree included)
        pass
    times, faces = [], None
    for k in range(args.moves):
        scene.frame_set(21 + k)
        t0 = time.perf_counter()
        ticks = 0
        while s.tick() not in ("done", "cached"):
            ticks += 1
        times.append(time.perf_counter() - t0)
        faces = live.want_at(scene).face_size
    comp = statistics.median(compositor_frame(scene) for _ in range(3))
    cam.starbow.live = False
    return dict(engine=engine, face=faces, samples=args.samples,
                move_to_preview_s=statistics.median(times), all_s=times, composite_s=comp)


def bench_playback(fly, folder, args):
    scene, cam = fresh(fly, folder, "CYCLES", 1, 640, 360)
    cam.starbow.live_face_size = args.playback_face
    cam.starbow.live_samples = 1
    frames = list(range(20, 20 + args.playback_frames))
    scene.frame_set(frames[0])
    cam.starbow.live = True
    s = live.session_for(scene)
    job = live.RangeJob(scene, frames)
    t0 = time.perf_counter()
    while not job.done:
        job.step()
    fill = time.perf_counter() - t0
    out = dict(fill_s=fill, frames=len(frames), face=args.playback_face)
    for w, h in ((640, 360), (1920, 1080)):
        scene.render.resolution_x, scene.render.resolution_y = w, h
        s.suspend()  # the canvas is the render size: build the tree again
        scene.frame_set(frames[0])
        assert s.show_cached()
        compositor_frame(scene)  # warm up
        times, cpu, change = [], [], []
        for _ in range(3):  # the first time round the range decodes each map once
            for f in frames:
                c0 = cpu_seconds()
                t0 = time.perf_counter()
                scene.frame_set(f)  # the handler shows the cached map
                t1 = time.perf_counter()
                compositor_frame(scene)
                times.append(time.perf_counter() - t0)
                change.append(t1 - t0)
                cpu.append(cpu_seconds() - c0)
        n = len(frames)
        med = statistics.median(times[n:])
        out[f"{w}x{h}"] = dict(frame_s=med, fps=1.0 / med, cpu_s=statistics.median(cpu[n:]),
                               change_s=statistics.median(change[n:]),
                               first_round_s=statistics.median(times[:n]))
    cam.starbow.live = False
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engines", nargs="+", default=["CYCLES", "BLENDER_EEVEE"])
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--moves", type=int, default=3)
    ap.add_argument("--face", type=int, default=0)
    ap.add_argument("--playback-frames", type=int, default=8)
    ap.add_argument("--playback-face", type=int, default=256)
    ap.add_argument("--skip-playback", action="store_true")
    ap.add_argument("--skip-moves", action="store_true",
                    help="only the playback part")
    args = ap.parse_args(argv)
    starbow.register()
    fly = load_flythrough()
    with tempfile.TemporaryDirectory(prefix="starbow_bench_live_") as folder:
        for engine in ([] if args.skip_moves else args.engines):
            r = bench_moves(fly, folder, engine, args)
            print(f"{r['engine']:<14} 640x360 preview, {r['face']}-px faces, {r['samples']} spp: "
                  f"camera move -> updated map median {r['move_to_preview_s']:.2f} s "
                  f"(runs {', '.join(f'{t:.2f}' for t in r['all_s'])}); compositor-only F12 "
                  f"{r['composite_s']:.3f} s", flush=True)
        if not args.skip_playback:
            p = bench_playback(fly, folder, args)
            print(f"Preview Range: {p['frames']} frames of {p['face']}-px faces, 1 spp Cycles, "
                  f"filled in {p['fill_s']:.1f} s", flush=True)
            for k in ("640x360", "1920x1080"):
                q = p[k]
                print(f"playback from the cache at {k}: median frame {q['frame_s'] * 1e3:.0f} ms"
                      f" = {q['fps']:.1f} fps (frame change {q['change_s'] * 1e3:.0f} ms + "
                      f"compositor-only render; CPU {q['cpu_s'] * 1e3:.0f} ms a frame; the first "
                      f"time round, decoding each map: {q['first_round_s'] * 1e3:.0f} ms)",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
