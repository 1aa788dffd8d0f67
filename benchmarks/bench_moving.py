"""Objects that move: how finely their meshes must be refined, and what moving costs.

Run: ``.venv/bin/python benchmarks/bench_moving.py [--part refinement|cost|all] [--quick]
[--scenes flythrough terrell] [--json FILE]``.

**Refinement** (``--part refinement``): the Terrell cube (``sample_scenes/terrell.py``, frame 3:
β = 0.9, the camera at rest) alone, one white emission, rendered by the direct method with a
1 px box filter (each pixel's value is the share of it the cube covers) at each subdivision
level forced from 0 up (``core.moving.refinement_level`` replaced for the run; the level it would
choose is recorded), against the exact coverage computed in numpy (``tests/support/moving_cube``:
each of ``ss²`` sub-pixel rays per pixel meets the cube's worldline; no mesh).  Two meshes: the
scene's (each face a 3 × 3 grid of quads) and a plain cube (one quad per face).  Errors, in
pixels of outline displacement:

* per image row (column) through the object's middle 80 %, the coverage difference summed over
  the row's left and right halves (the column's top and bottom halves): how far the rendered
  outline's side lies from the exact one there; *mean* and *max* of their sizes;

and the same for the cube at rest (frame 1: the mesh is exact there), which is the measurement's
floor (sampling noise, ``--samples``).  Also the render time at each level.

**Cost** (``--part cost``): the time of a frame (``pipeline.render_frame``: the direct method,
and the full capture's cubemap, each run into a fresh cache folder so that it captures) of a
scene with moving objects against the same scene with them at rest, repeated and interleaved
(medians), and where the extra time goes: four variants of each frame, *rest* (no object
moves), *aov* (the moving objects' ``ln D_e`` AOVs and their materials' nodes, but no geometry
modifier: ``MotionCapture._add_modifier`` skipped), *level 0* (the motion modifier without
subdivision) and *auto* (as Starbow renders it: the level ``refinement_level`` picks).  Every
moving variant includes the holdout render that splits the moving objects from the rest
(``CaptureSession._render_static``: a border render of each view that sees a moving object);
its time is recorded too (``holdout``, inside ``render`` / ``capture``), and so are the steps
whose data the moving part and its ``ln D_e`` add channels to (``stitch``, ``split``,
``map_write``: the map's cache file, inside ``capture``).  Scenes (``--scenes``): the
fly-through at frame 25 (the tunnel and one moving object, the ship) and Terrell at frame 3
(three moving objects, little else).

Nothing here is a test: it prints figures (and ``--json`` writes them).
"""

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, os.pardir, "tests"))  # the tests' support package
sys.path.insert(0, os.path.join(HERE, os.pardir, "sample_scenes"))

import bpy  # noqa: E402  (first: the Blender glue's bmesh and mathutils need it)
from bpy_extras import anim_utils  # noqa: E402

import flythrough  # noqa: E402
import scene_kit  # noqa: E402
import terrell  # noqa: E402
from starbow.addon import registration  # noqa: E402
from starbow.addon.blender import capture  # noqa: E402
from starbow.addon.blender import moving as blender_moving  # noqa: E402
from starbow.addon.blender import pipeline  # noqa: E402
from starbow.addon.core import moving as core_moving  # noqa: E402
from starbow.addon.core import sphere  # noqa: E402
from starbow.addon.core.radiance_map import RadianceMap  # noqa: E402
from support import moving_cube as mc  # noqa: E402
from support.images import read_rgb  # noqa: E402

# --------------------------------------------------------------------------------------------
# Instruments: a forced level, the set-up's own time
# --------------------------------------------------------------------------------------------

_SETUP = []  # seconds of each MotionCapture set-up
_HOLDOUT = []  # seconds of each view's holdout (border) render and its read
_PARTS = {}  # seconds of the data handling that moving objects add channels to, per step


@contextlib.contextmanager
def forced_level(level, chosen):
    """Every moving object subdivided ``level`` times (None: as Starbow picks); the level and
    expected error Starbow would pick are appended to ``chosen``."""
    original = core_moving.refinement_level

    def patched(points, edges, origin, beta, observer, pixel_angle, *args, **kw):
        auto = original(points, edges, origin, beta, observer, pixel_angle, *args, **kw)
        err0 = core_moving.chord_error(points, edges, origin, beta, observer) / pixel_angle
        chosen.append({"level": auto[0], "expected_px": auto[1], "level0_px": err0,
                       "edges": len(edges)})
        if level is None:
            return auto
        return level, err0 / 4.0 ** level

    core_moving.refinement_level = patched
    try:
        yield
    finally:
        core_moving.refinement_level = original


@contextlib.contextmanager
def without_modifier():
    """The moving objects' AOVs, but no motion modifier (the 'aov' variant)."""
    original = blender_moving.MotionCapture._add_modifier
    blender_moving.MotionCapture._add_modifier = lambda self, ob, m, level: None
    try:
        yield
    finally:
        blender_moving.MotionCapture._add_modifier = original


def _timed_init(original):
    def init(self, *args, **kw):
        t0 = time.perf_counter()
        original(self, *args, **kw)
        _SETUP.append(time.perf_counter() - t0)
    return init


def _timed_static(original):
    def static(self, *args, **kw):
        t0 = time.perf_counter()
        try:
            return original(self, *args, **kw)
        finally:
            _HOLDOUT.append(time.perf_counter() - t0)
    return static


def _timed_part(key, original):
    def part(*args, **kw):
        t0 = time.perf_counter()
        try:
            return original(*args, **kw)
        finally:
            _PARTS[key] = _PARTS.get(key, 0.0) + time.perf_counter() - t0
    return part


blender_moving.MotionCapture.__init__ = _timed_init(blender_moving.MotionCapture.__init__)
capture.CaptureSession._render_static = _timed_static(capture.CaptureSession._render_static)
# the steps whose data the moving part and ln D_e add channels to
capture.CaptureSession.split = _timed_part("split", capture.CaptureSession.split)
sphere.stitch_cube_to_equirect = _timed_part("stitch", sphere.stitch_cube_to_equirect)
RadianceMap.save = _timed_part("map_write", RadianceMap.save)


def registered():
    if not hasattr(bpy.types.Object, "starbow"):
        registration.register()


# --------------------------------------------------------------------------------------------
# Refinement: the rendered cube against its exact coverage
# --------------------------------------------------------------------------------------------

def refinement_scene(resolution, samples, mesh):
    """The Terrell scene with only its cube, in one white emission, box-filtered (1 px)."""
    sc = terrell.build(None, resolution=resolution, samples=samples)
    sc.cycles.pixel_filter_type = "BOX"
    sc.cycles.filter_width = 1.0
    sc.cycles.use_adaptive_sampling = False
    for name in (terrell.SPHERE, terrell.RECEDING, terrell.LAMPS):
        sc.objects[name].hide_render = True
    cube = sc.objects[terrell.CUBE]
    white = scene_kit.emission_material("White", rgb=(1.0, 1.0, 1.0))
    if mesh == "plain":
        verts, faces, _ = terrell.cube_faces(cells=1)
        me = bpy.data.meshes.new("Plain cube")
        me.from_pydata(verts, [], faces)
        me.update()
        cube.data = me
    cube.data.materials.clear()
    cube.data.materials.append(white)
    cube.data.polygons.foreach_set("material_index", [0] * len(cube.data.polygons))
    return sc, cube


def pixel_rays(width, height, rotation, lens, rows, ss, sensor=36.0):
    """World directions of ``ss × ss`` uniform sub-pixel rays of image rows ``rows`` (a range) of
    a perspective camera (sensor fit horizontal), shape ``(len(rows), width, ss², 3)``."""
    off = (np.arange(ss) + 0.5) / ss
    scale = sensor / lens / width
    xs = ((np.arange(width)[:, None] + off).reshape(-1) - width / 2) * scale
    ys = (height / 2 - (np.asarray(rows)[:, None] + off).reshape(-1)) * scale
    xx, yy = np.meshgrid(xs, ys)
    cam = np.stack([xx, yy, -np.ones_like(xx)], -1)
    cam /= np.linalg.norm(cam, axis=-1, keepdims=True)
    world = cam @ np.asarray(rotation, float).T
    n = len(rows)
    return world.reshape(n, ss, width, ss, 3).transpose(0, 2, 1, 3, 4).reshape(n, width,
                                                                              ss * ss, 3)


def exact_coverage(sc, cube, frame, ss, chunk=8):
    """The share of each pixel the moving cube covers, from ``ss²`` rays per pixel."""
    sc.frame_set(frame)
    w, h = sc.render.resolution_x, sc.render.resolution_y
    cam = sc.camera
    rot = np.array(cam.matrix_world.to_3x3())
    loc = np.array(cube.matrix_world.translation)
    own = np.array(cube.matrix_world.to_3x3())
    beta = np.array(cube.starbow.velocity)
    x_c = np.array(cam.matrix_world.translation)
    cov = np.zeros((h, w))
    for r0 in range(0, h, chunk):
        rows = range(r0, min(h, r0 + chunk))
        d = pixel_rays(w, h, rot, cam.data.lens, rows, ss)
        s, _, _ = mc.box_first_hit(np.broadcast_to(x_c, d.shape), d, loc, terrell.CUBE_HALF,
                                   beta, own)
        cov[r0:r0 + len(rows)] = np.isfinite(s).mean(-1)
    return cov


def outline_error(coverage, exact):
    """``(mean, max)`` displacement of the outline in px (module docstring).

    Per image row through the middle 80 % of the object, the coverage difference summed over
    the row's left (right) half is how far the rendered outline's left (right) side lies from the
    exact one along the row; per column likewise for its top and bottom.  (The outline of the
    Terrell cube is within a few degrees of those directions; the corners, where the mesh's
    vertices are exact, are left out.)
    """
    diff = coverage - exact
    inside = exact > 0.5
    rows, cols = np.nonzero(inside.any(1))[0], np.nonzero(inside.any(0))[0]
    r0, r1, c0, c1 = rows[0], rows[-1], cols[0], cols[-1]
    mid_r = slice(r0 + (r1 - r0) // 10, r1 - (r1 - r0) // 10 + 1)
    mid_c = slice(c0 + (c1 - c0) // 10, c1 - (c1 - c0) // 10 + 1)
    xc, yc = (c0 + c1) // 2, (r0 + r1) // 2
    shifts = np.abs(np.concatenate([diff[mid_r, :xc].sum(1), diff[mid_r, xc:].sum(1),
                                    diff[:yc, mid_c].sum(0), diff[yc:, mid_c].sum(0)]))
    return float(shifts.mean()), float(shifts.max())


def render_coverage(sc, frame, path, samples):
    r = pipeline.render_frame(sc, frame, path, pipeline.FrameSettings(
        method="direct", effects="geometry", exposure=0.0, samples=samples))
    y = read_rgb(path).mean(-1)
    return y, r


def refinement(resolutions, meshes, levels, samples, ss, log):
    registered()
    rows = []
    with tempfile.TemporaryDirectory(prefix="starbow-bench-moving-") as tmp:
        for res in resolutions:
            for mesh in meshes:
                sc, cube = refinement_scene(res, samples, mesh)
                floor_img, _ = render_coverage(sc, 1, os.path.join(tmp, "rest.exr"), samples)
                rest = exact_coverage(sc, cube, 1, ss)
                full = float(np.median(floor_img[rest == 1.0]))
                f_mean, f_max = outline_error(floor_img / full, rest)
                exact = exact_coverage(sc, cube, 3, ss)
                for level in levels:
                    chosen = []
                    with forced_level(level, chosen):
                        img, r = render_coverage(sc, 3, os.path.join(tmp, f"l{level}.exr"),
                                                 samples)
                    mean, mx = outline_error(img / full, exact)
                    auto = chosen[0]
                    row = {"resolution": list(res), "mesh": mesh, "level": level,
                           "mean_px": round(mean, 4), "max_px": round(mx, 4),
                           "chord_expected_px": round(auto["level0_px"] / 4.0 ** level, 4),
                           "auto_level": auto["level"],
                           "auto_expected_px": round(auto["expected_px"], 4),
                           "floor_mean_px": round(f_mean, 4), "floor_max_px": round(f_max, 4),
                           "faces": 0,
                           "seconds": round(r.timings["total"], 3)}
                    row["faces"] = (6 * (terrell.CELLS ** 2 if mesh == "grid" else 1)
                                    * 4 ** level)
                    rows.append(row)
                    log(f"{res[0]}×{res[1]} {mesh:5s} level {level}: outline error mean "
                        f"{mean:.3f} px, max {mx:.3f} px (chord estimate "
                        f"{row['chord_expected_px']:.3f}; at rest {f_mean:.3f} / {f_max:.3f}); "
                        f"Starbow picks {auto['level']} ({auto['expected_px']:.3f} px); "
                        f"{r.timings['total']:.2f} s")
    return rows


# --------------------------------------------------------------------------------------------
# Cost: moving against at rest
# --------------------------------------------------------------------------------------------

def _velocity_curves(ob):
    ad = ob.animation_data
    if ad is None or ad.action is None:
        return []
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    return [fc for fc in bag.fcurves if fc.data_path == "starbow.velocity"]


def cost_scene(name, quick):
    """``(scene, frame, set_moving)``: the scene at its frame and a switch between its moving
    objects moving (True) and at rest (False)."""
    if name == "flythrough":
        res = (240, 135) if quick else (480, 270)
        sc = flythrough.build(None, resolution=res, samples=4 if quick else 16, overlay=False)
        ship = sc.objects[flythrough.SHIP]

        def set_moving(on):
            ship.starbow.velocity_mode = "MOTION" if on else "WORLD"
            ship.starbow.velocity = (0.0, 0.0, 0.0)

        return sc, 25, set_moving
    res = (320, 180) if quick else (640, 360)
    sc = terrell.build(None, resolution=res, samples=4 if quick else 16)
    obs = [sc.objects[n] for n in (terrell.CUBE, terrell.SPHERE, terrell.RECEDING)]
    curves = {ob.name: _velocity_curves(ob) for ob in obs}
    sc.frame_set(3)

    def set_moving(on):
        for ob in obs:
            for fc in curves[ob.name]:
                fc.mute = not on
            if not on:
                ob.starbow.velocity = (0.0, 0.0, 0.0)

    return sc, 3, set_moving


VARIANTS = ("rest", "aov", "level 0", "auto")


def cost(scenes, methods, repeats, quick, log):
    registered()
    out = {}
    with tempfile.TemporaryDirectory(prefix="starbow-bench-moving-") as tmp:
        for name in scenes:
            sc, frame, set_moving = cost_scene(name, quick)
            face = 128 if quick else 256
            def settings(method, run):
                if method == "direct":
                    return pipeline.FrameSettings(method="direct")
                # a fresh cache folder: every run captures (never a map of another run)
                return pipeline.FrameSettings(method="cubemap", capture="full", face_size=face,
                                              cache_dir=os.path.join(tmp, f"cache_{run}"))
            run = 0
            runs = {(m, v): [] for m in methods for v in VARIANTS}
            levels = {}
            for k in range(repeats + 1):  # the first round warms up (kernels, shaders)
                for method in methods:
                    for variant in VARIANTS:
                        set_moving(variant != "rest")
                        chosen = []
                        _SETUP.clear()
                        _HOLDOUT.clear()
                        _PARTS.clear()
                        ctx = (without_modifier() if variant == "aov"
                               else forced_level(0 if variant == "level 0" else None, chosen))
                        run += 1
                        with ctx:
                            r = pipeline.render_frame(sc, frame, os.path.join(tmp, "f.exr"),
                                                      settings(method, run))
                        assert not r.cache_hit
                        if chosen:
                            levels[variant] = [c["level"] if variant == "auto" else 0
                                               for c in chosen]
                        if k:
                            t = {key: round(v, 4) for key, v in r.timings.items()
                                 if isinstance(v, float)}
                            t["motion_setup"] = round(sum(_SETUP), 4)
                            t["holdout"] = round(sum(_HOLDOUT), 4)
                            t["holdout_views"] = len(_HOLDOUT)
                            t.update({key: round(v, 4) for key, v in _PARTS.items()})
                            runs[method, variant].append(t)
            res = {}
            for method in methods:
                rest = statistics.median(t["total"] for t in runs[method, "rest"])
                res[method] = {}
                for variant in VARIANTS:
                    rows = runs[method, variant]
                    med = {key: round(statistics.median(t.get(key, 0.0) for t in rows), 4)
                           for key in sorted({k2 for t in rows for k2 in t})}
                    med["ratio"] = round(med["total"] / rest, 3)
                    res[method][variant] = med
                    stage = "render" if method == "direct" else "capture"
                    log(f"{name} {method:6s} {variant:8s}: {med['total']:.2f} s "
                        f"({med['ratio']:.3f} × at rest; {stage} {med.get(stage, 0):.2f} s, "
                        f"motion set-up {med['motion_setup']:.3f} s, holdout render "
                        f"{med['holdout']:.2f} s in {med['holdout_views']:.0f} views)")
            out[name] = {"frame": frame, "resolution": [sc.render.resolution_x,
                                                        sc.render.resolution_y],
                         "samples": sc.cycles.samples, "face_size": face,
                         "levels": levels, "repeats": repeats, "methods": res}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("refinement", "cost", "all"), default="all")
    p.add_argument("--quick", action="store_true", help="small sizes, few samples and repeats")
    p.add_argument("--samples", type=int, default=None,
                   help="refinement renders' samples per pixel (default 128, --quick 64)")
    p.add_argument("--resolutions", nargs="+", default=None, metavar="WxH",
                   help="refinement image sizes (default 640x360, --quick 320x180)")
    p.add_argument("--levels", type=int, default=None,
                   help="refinement: levels 0 … N−1 (default 5, --quick 3)")
    p.add_argument("--repeats", type=int, default=None, help="cost rounds (default 5, quick 1)")
    p.add_argument("--scenes", nargs="+", choices=("flythrough", "terrell"),
                   default=["flythrough", "terrell"], help="cost: the scenes (default both)")
    p.add_argument("--json", help="write the figures here")
    a = p.parse_args(argv)

    def log(line):
        print(line, flush=True)

    out = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                       "blender": bpy.app.version_string}, "quick": a.quick}
    t0 = time.perf_counter()
    if a.part in ("refinement", "all"):
        samples = a.samples or (64 if a.quick else 128)
        sizes = a.resolutions or (["320x180"] if a.quick else ["640x360"])
        resolutions = [tuple(int(v) for v in size.split("x")) for size in sizes]
        levels = range(a.levels or (3 if a.quick else 5))
        out["refinement"] = refinement(resolutions, ("grid", "plain"), levels, samples,
                                       4 if a.quick else 8, log)
        out["refinement_samples"] = samples
    if a.part in ("cost", "all"):
        repeats = a.repeats or (1 if a.quick else 5)
        out["cost"] = cost(a.scenes, ("direct", "full"), repeats, a.quick, log)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    if a.json:
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1, ensure_ascii=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
