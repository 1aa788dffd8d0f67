# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark one relativistic frame end to end: ``pipeline.render_frame`` at 1920 × 1080.

Scene: the tunnel (``sample_scenes/tunnel.py``: 3 500 K, 5 900 K and 10 000 K emitters, three
basis channels), Cycles on the CPU, moving at β = (0, 0.6, 0).  Per frame and face size (default:
the default face size, i.e. the output width, 1920; and 512), the time of each stage:

* ``capture``: everything :func:`pipeline.bake_frame` does, split into

  - ``cache key``: :func:`cache.capture_key` (a snapshot of the file's state, hashed), run
    before the capture and again after it;
  - ``render`` / ``read`` / ``stitch`` / ``split`` / ``setup``: the ``info['timings']`` of
    :func:`capture.capture_radiance_map` (the six Cycles face renders, reading their EXRs,
    cube → equirect, closing the light groups);
  - ``cache write``: saving the map to the cache (:meth:`RadianceMap.save`, twice: under the
    key before and after the capture);

* ``lut``: :func:`frame.build_lut`;
* ``compositor setup``: :func:`compositor.lens_compositor` (building the lens group, uploading the
  maps, the canvas and the LUT as Blender images) — not in ``FrameResult.timings``;
* ``composite``: the compositor evaluating the lens (``render()``, no file);
* ``write``: saving the result (EXR, 32-bit float, ZIP);
* ``close``: removing the compositor's images and tree.

Memory per stage: the peak resident set size (``VmHWM``, reset with ``/proc/self/clear_refs``
at every stage boundary, so each stage's peak is its own) and the peak of numpy/Python
allocations (``tracemalloc``).  (The resets reset ``ru_maxrss`` too, so the process's peak is
the largest stage peak.)  Medians over ``--runs`` frames; every frame captures again, since in
one session a ``render_frame`` never finds the map the previous one cached (the file's state,
which keys the cache, changes with every frame).

Then the composite alone, A/B in one process: the same compositor set-up rendered
``--composite-runs`` times without the allocator tuning every Starbow composite gets (A:
``compositor.ALLOCATOR_TUNING`` off), with it (B), and without it again (A').  Wall times on a shared machine
drift with its load; the CPU and system seconds of each composite are reported too.
``--ab-map-width 7680`` runs the A/B on synthetic maps (no capture needed).

Run:  ``.venv/bin/python benchmarks/bench_pipeline.py [--runs 3] [--face-sizes 0 512]
[--samples 8] [--composite-runs 7] [--json OUT]`` (face size 0 = the default; ``--runs 2 3``
gives 2 frames at the first face size and 3 at the second).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc

import numpy as np

import bpy  # noqa: E402  (after numpy)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, os.pardir)
sys.path.insert(0, HERE)

from _util import script_args  # noqa: E402
from starbow.addon.blender import cache, capture, compositor, frame, pipeline  # noqa: E402
from starbow.node_groups import lens  # noqa: E402
from starbow.addon.core import sphere  # noqa: E402
from starbow.addon.core.radiance_map import RadianceMap  # noqa: E402

VELOCITY = (0.0, 0.6, 0.0)


# --------------------------------------------------------------------------------------------
# Per-stage peaks
# --------------------------------------------------------------------------------------------

def _status_kb(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def _reset_hwm():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # reset the peak RSS (VmHWM) to the current RSS
        return True
    except OSError:
        return False


class Meter:
    """Wall time and peak memory of nested stages.  At every boundary the peaks so far are
    folded into every open stage and then reset, so a stage's peak covers exactly its time."""

    def __init__(self):
        self.stack = []
        self.can_reset = _reset_hwm()
        self.max_rss = 0  # the process's peak (ru_maxrss is reset along with VmHWM)
        self.start()

    def start(self):
        self.time, self.rss, self.py, self.calls = {}, {}, {}, {}
        self.baseline_rss = _status_kb("VmRSS")
        self._fold()

    def _fold(self):
        rss = _status_kb("VmHWM") if self.can_reset else _status_kb("VmRSS")
        self.max_rss = max(self.max_rss, rss)
        py = tracemalloc.get_traced_memory()[1] if tracemalloc.is_tracing() else 0
        for s in self.stack:
            self.rss[s] = max(self.rss.get(s, 0), rss)
            self.py[s] = max(self.py.get(s, 0), py)
        if self.can_reset:
            _reset_hwm()
        if tracemalloc.is_tracing():
            tracemalloc.reset_peak()

    def wrap(self, name, fn):
        @functools.wraps(fn)
        def inner(*a, **k):
            self._fold()
            self.stack.append(name)
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.time[name] = self.time.get(name, 0.0) + time.perf_counter() - t0
                self.calls[name] = self.calls.get(name, 0) + 1
                self._fold()
                self.stack.pop()
        return inner


def instrument(meter):
    """Wrap the pipeline's stages (module globals and class attributes, as they are called)."""
    captured = {}
    orig_crm = capture.capture_radiance_map

    def crm(*a, **k):
        rmap = orig_crm(*a, **k)
        captured["timings"] = dict(rmap.info["timings"])
        return rmap

    pipeline.bake_frame = meter.wrap("capture", pipeline.bake_frame)
    cache.capture_key = meter.wrap("cache key", cache.capture_key)
    capture.capture_radiance_map = meter.wrap("capture renders", crm)
    sphere.stitch_cube_to_equirect = meter.wrap("stitch", sphere.stitch_cube_to_equirect)
    RadianceMap.save = meter.wrap("cache write", RadianceMap.save)
    frame.build_lut = meter.wrap("lut", frame.build_lut)
    pipeline.lens_compositor = meter.wrap("compositor setup", pipeline.lens_compositor)
    compositor.write_composite = meter.wrap("composite + write", compositor.write_composite)
    compositor.Compositor.remove = meter.wrap("close", compositor.Compositor.remove)
    return captured


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------

STAGE_ROWS = ("capture", "cache key", "render", "read", "stitch", "split", "setup", "cache write",
              "lut", "compositor setup", "composite", "write", "close", "total", "cpu")


def frame_rows(scene, face, runs, folder, meter, captured):
    rows = []
    for k in range(runs):
        meter.start()
        c0 = _cpu_s()
        settings = pipeline.FrameSettings(velocity=VELOCITY, face_size=face or None,
                                          cache_dir=os.path.join(folder, "cache"))
        res = pipeline.render_frame(scene, scene.frame_current,
                                    os.path.join(folder, f"frame_{face}_{k}.exr"), settings)
        t = dict(res.timings)
        ct = captured.get("timings", {})
        row = {"capture": t["capture"], "cache key": meter.time.get("cache key", 0.0),
               **{s: ct.get(s, 0.0) for s in ("render", "read", "stitch", "split", "setup")},
               "cache write": meter.time.get("cache write", 0.0), "lut": t["lut"],
               "compositor setup": meter.time.get("compositor setup", 0.0),
               "composite": t["composite"], "write": t["write"],
               "close": meter.time.get("close", 0.0), "total": t["total"],
               "cpu": _cpu_s() - c0, "cache_hit": res.cache_hit,
               "peak_rss_mb": {s: v / 1024 for s, v in meter.rss.items()},
               "peak_numpy_mb": {s: v / 2**20 for s, v in meter.py.items()},
               "baseline_rss_mb": meter.baseline_rss / 1024}
        rows.append(row)
    med = {s: statistics.median(r[s] for r in rows) for s in STAGE_ROWS}
    peaks = {s: max(r["peak_rss_mb"].get(s, 0.0) for r in rows) for s in rows[0]["peak_rss_mb"]}
    numpy_peaks = {s: max(r["peak_numpy_mb"].get(s, 0.0) for r in rows)
                   for s in rows[0]["peak_numpy_mb"]}
    n = pipeline.resolve_face_size(scene, scene.camera, pipeline.FrameSettings(
        face_size=face or None))
    return {"face_size": n, "map": [4 * n, 2 * n], "runs": runs, "median_s": med,
            "peak_rss_mb": peaks, "peak_numpy_mb": numpy_peaks,
            "baseline_rss_mb": min(r["baseline_rss_mb"] for r in rows),
            "cache_hits": [r["cache_hit"] for r in rows], "all_runs": rows}


def _cpu_s():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _sys_s():
    return resource.getrusage(resource.RUSAGE_SELF).ru_stime


def composite_ab(scene, face, runs, folder, map_width=None):
    """The composite alone, repeated on one compositor set-up: A without the allocator tuning,
    B with it (:func:`compositor.tuned_allocator`), A' without again.

    The map is the one the frames captured at ``face`` (else a fresh capture), or, with
    ``map_width``, synthetic smooth maps of that width (``bench_lens.smooth_maps``)."""
    settings = pipeline.FrameSettings(velocity=VELOCITY, face_size=face or None,
                                      cache_dir=os.path.join(folder, "cache"))
    ctx = pipeline.frame_context(scene, scene.frame_current, settings)
    n = pipeline.resolve_face_size(scene, ctx.camera_object, settings)
    rmap = None
    if map_width:
        from bench_lens import smooth_maps

        basis = tuple(smooth_maps(map_width, map_width // 2, 3))
        rmap = RadianceMap(temperatures=(3500.0, 5900.0, 10000.0), basis=basis,
                           combined=sum(basis), default_temperature=5900.0,
                           observer=(0.0, 0.0, 0.0), face_size=map_width // 4)
        n = None
    cache = os.path.join(folder, "cache")
    entries = sorted((os.path.join(cache, e) for e in os.listdir(cache)), key=os.path.getmtime,
                     reverse=True) if os.path.isdir(cache) else []
    for path in entries if rmap is None else []:  # the map the frames made
        m = RadianceMap.load(path)
        if m.face_size == n:
            rmap = m
            break
    if rmap is None:
        rmap = pipeline.bake_frame(scene, ctx.frame, settings)
    lut = frame.build_lut(rmap.temperatures)
    comp = compositor.lens_compositor(scene, rmap, lut)
    values = lens.lens_inputs(ctx.camera, ctx.velocity.beta, lut, ctx.effects, ctx.exposure,
                              interpolation=ctx.interpolation)
    out = os.path.join(folder, "ab.exr")
    res = {"map": list(np.shape(rmap.basis[0])[:2][::-1])}
    try:
        def series(label):
            ts, cpu, sys_ = [], [], []
            for _ in range(runs + 1):
                c0, s0 = _cpu_s(), _sys_s()
                ts.append(comp.render(scene, values, out)["composite"])
                cpu.append(_cpu_s() - c0)  # composite + write
                sys_.append(_sys_s() - s0)
            res[label] = {"first_s": ts[0], "median_s": statistics.median(ts[1:]),
                          "min_s": min(ts[1:]), "median_cpu_s (with write)":
                          statistics.median(cpu[1:]), "median_sys_s (with write)":
                          statistics.median(sys_[1:]), "runs": runs}

        tuning = compositor.ALLOCATOR_TUNING
        compositor.ALLOCATOR_TUNING = False
        series("A: glibc defaults")
        compositor.ALLOCATOR_TUNING = True
        series("B: tuned allocator")
        # without it again, to see how much of A → B is drift in the machine's load
        compositor.ALLOCATOR_TUNING = False
        series("A': defaults again")
    finally:
        compositor.ALLOCATOR_TUNING = tuning
        comp.remove()
    return res


def load_tunnel():
    spec = importlib.util.spec_from_file_location(
        "starbow_sample_tunnel", os.path.join(ROOT, "sample_scenes", "tunnel.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def print_table(results):
    faces = results["frames"]
    if not faces:
        print("(no frames)")
    head = f"{'stage':<18}" + "".join(f"{'face ' + str(f['face_size']) + ' (s)':>18}"
                                      for f in faces)
    print(head)
    for s in STAGE_ROWS:
        print(f"{s:<18}" + "".join(f"{f['median_s'][s]:>18.3f}" for f in faces))
    print(f"{'peak RSS (MB)':<18}" + "".join(
        f"{max(f['peak_rss_mb'].values()):>18.0f}" for f in faces))
    keys = ["capture", "capture renders", "stitch", "cache key", "cache write", "lut",
            "compositor setup", "composite + write", "close"]
    for k in keys:
        print(f"  RSS {k:<14}" + "".join(f"{f['peak_rss_mb'].get(k, 0):>18.0f}" for f in faces))
    for k in keys:
        print(f"  numpy {k:<12}" + "".join(f"{f['peak_numpy_mb'].get(k, 0):>18.0f}"
                                          for f in faces))
    print(f"composite A/B on a {results['composite_ab']['map']} map:")
    for label, r in results["composite_ab"].items():
        if isinstance(r, dict):
            print(f"composite {label:<24} first {r['first_s']:.3f} s, median {r['median_s']:.3f}"
                  f" s, min {r['min_s']:.3f} s, CPU (with write) "
                  f"{r['median_cpu_s (with write)']:.3f} s of which system "
                  f"{r['median_sys_s (with write)']:.3f} s")
    print(f"process peak RSS: {results['peak_rss_mb']:.0f} MB (ru_maxrss after the VmHWM resets: "
          f"{results['ru_maxrss_mb']:.0f} MB); load average at the start "
          f"{results['loadavg_start']}, at the end {results['loadavg_end']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[3],
                    help="frames per face size (one number per face size; the last repeats)")
    ap.add_argument("--face-sizes", type=int, nargs="*", default=[0, 512],
                    help="0 = the default face size (the output width)")
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples of the capture")
    ap.add_argument("--composite-runs", type=int, default=7)
    ap.add_argument("--ab-face-size", type=int, default=0,
                    help="A/B on the map captured at this face size (0 = the default)")
    ap.add_argument("--ab-map-width", type=int, default=None,
                    help="A/B on synthetic maps of this width instead")
    ap.add_argument("--no-tracemalloc", action="store_true")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args(argv)

    if not args.no_tracemalloc:
        tracemalloc.start()
    meter = Meter()
    with tempfile.TemporaryDirectory(prefix="starbow_bench_") as folder:
        tunnel = load_tunnel()
        t0 = time.perf_counter()
        scene = tunnel.build(os.path.join(folder, "tunnel.blend"), resolution=(1920, 1080),
                             samples=args.samples)
        build_s = time.perf_counter() - t0
        scene.render.compositor_device = "CPU"
        captured = instrument(meter)
        results = {
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "blender": bpy.app.version_string,
                        "threads": scene.render.threads if scene.render.threads_mode == "FIXED"
                        else "auto", "reset_vmhwm": meter.can_reset,
                        "tracemalloc": tracemalloc.is_tracing()},
            "output": [1920, 1080], "samples": args.samples, "velocity": VELOCITY,
            "scene_build_s": build_s, "frames": [], "loadavg_start": os.getloadavg(),
        }
        for i, face in enumerate(args.face_sizes):
            runs = args.runs[min(i, len(args.runs) - 1)]
            results["frames"].append(frame_rows(scene, face, runs, folder, meter, captured))
        results["composite_ab"] = composite_ab(scene, args.ab_face_size, args.composite_runs,
                                               folder, args.ab_map_width)
    results["peak_rss_mb"] = meter.max_rss / 1024
    results["ru_maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    results["loadavg_end"] = os.getloadavg()
    print_table(results)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2, default=float)
    return results


if __name__ == "__main__":
    main(script_args())
