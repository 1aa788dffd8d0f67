# SPDX-License-Identifier: GPL-3.0-or-later
"""The default (``--method auto`` / ``--capture auto``) against every fixed choice, per shot.

Whole ``starbow render`` processes, side by side: every round runs each variant of each shot
once (in that order, so a busy machine slows all of them alike), each in a fresh folder with a
copy of the shot's .blend (a cold map cache).  Reported: the median wall time over the rounds
of each variant, its ratio to a plain Blender render of the same frames (a process that opens
the .blend and renders them with Blender's own camera: the unit) and to the best fixed choice,
the path the default took (the plan's progress line) and the frames served by a cached map.

Shots (an artist's lit scene: a ground plane, lit objects under a sun and an area light, a
3 500 K lamp globe, a sky-blue world; 50 mm):

* ``single``   one frame, β = 0.9 along the view;
* ``rest``     the camera at rest, β keyed 0 → 0.9 over ``--frames`` frames (one map can
               serve them all);
* ``moving``   the camera flies forward (keyed location), β = 0.5 along the view;
* ``eevee``    ``rest`` with Eevee (``--eevee-samples``, ``--eevee-frames``);
* ``movers``   ``rest`` with one sphere moving at β = 0.5 (no map serves two frames).

Variants: ``plain`` (Blender's own render), ``default`` (no option), ``direct``
(``--method direct``; not with Eevee), ``full`` (``--capture full``, its automatic face size),
``full-N`` (``--capture full --face-size N``, one run per ``--fixed-face`` size, labelled
``full-256`` ...), ``adaptive``
(``--capture adaptive``).  The runs named in ``--slow`` (per-frame captures at each frame's
own face size, which take many minutes on 2 cores) are made in the first round only.  A run
longer than ``--run-timeout`` is stopped and reported as such.  ``--accuracy FACE`` also
measures what each run's time buys on the shots at rest: the mean absolute difference of its
first frame (β = 0, the finest any frame of the range needs) from a ``--face-size FACE``
render of it.

Run:  ``.venv/bin/python benchmarks/bench_defaults.py [--size 256 144] [--samples 16]
[--frames 4] [--repeats 3] [--shots single rest moving eevee movers] [--variants ...]
[--fixed-face 256 512] [--accuracy 1024]
[--json docs/bench_defaults.json] [--chart docs/bench_defaults.png]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHOTS = ("single", "rest", "moving", "eevee", "movers")
VARIANTS = ("plain", "default", "direct", "full", "full-N", "adaptive")
CLI = (sys.executable, "-m", "starbow.addon.app.cli")
#: Long runs made once (``--slow``): per-frame captures that no plan would choose.
SLOW = ("moving:full", "movers:full", "eevee:adaptive", "eevee:full")

PLAIN = r'''
import sys, time
import bpy
blend, out, first, last = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
bpy.ops.wm.open_mainfile(filepath=blend, load_ui=False)
scene = bpy.context.scene
for f in range(first, last + 1):
    scene.frame_set(f)
    scene.render.filepath = out.replace("####", f"{f:04d}")
    r = bpy.ops.render.render(write_still=True)
    assert "FINISHED" in r, r
'''


# ------------------------------------------------------------------------------ the scenes

def build(folder, shot, size, samples, frames, eevee_samples):
    """Build the shot's .blend in ``folder`` (run inside bpy, the add-on registered)."""
    import bpy

    sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))
    import scene_kit as kit

    engine = "BLENDER_EEVEE" if shot == "eevee" else "CYCLES"
    scene = kit.fresh_scene("Shot", engine=engine, resolution=tuple(size),
                            samples=eevee_samples if shot == "eevee" else samples,
                            world="Sky", world_strength=1.0, view_transform="AgX")
    bg = scene.world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.35, 0.5, 0.8, 1.0)

    def principled(name, rgb, rough=0.5, metal=0.0):
        m = bpy.data.materials.new(name)
        p = m.node_tree.nodes["Principled BSDF"]
        p.inputs["Base Color"].default_value = (*rgb, 1.0)
        p.inputs["Roughness"].default_value = rough
        p.inputs["Metallic"].default_value = metal
        return m

    def add(op, name, mat, **kw):
        op(**kw)
        ob = bpy.context.active_object
        ob.name = name
        ob.data.materials.append(mat)
        return ob

    add(bpy.ops.mesh.primitive_plane_add, "Ground", principled("Ground", (0.3, 0.28, 0.25), 0.8),
        size=60.0, location=(0, 10, 0))
    objects = [((-2.5, 4, 1), "cube", (0.8, 0.15, 0.1)), ((1.5, 7, 1.2), "sphere", (0.1, 0.5, 0.8)),
               ((4, 12, 2), "cube", (0.9, 0.8, 0.2)), ((-5, 14, 1.5), "sphere", (0.2, 0.7, 0.3)),
               ((0.5, 18, 3), "cube", (0.7, 0.7, 0.75)), ((6, -3, 1), "sphere", (0.6, 0.2, 0.6)),
               ((-6, 0, 1), "cube", (0.9, 0.5, 0.1))]
    for i, (loc, kind, rgb) in enumerate(objects):
        mat = principled(f"M{i}", rgb, 0.35, 0.3 if kind == "sphere" else 0.0)
        if kind == "cube":
            ob = add(bpy.ops.mesh.primitive_cube_add, f"Cube{i}", mat, size=2.0, location=loc)
            ob.rotation_euler = (0, 0, 0.4 * i)
        else:
            ob = add(bpy.ops.mesh.primitive_uv_sphere_add, f"Sphere{i}", mat, radius=1.0,
                     location=loc, segments=48, ring_count=24)
            bpy.ops.object.shade_smooth()
    globe = add(bpy.ops.mesh.primitive_uv_sphere_add, "Lamp globe",
                kit.emission_material("Lamp 3500 K", 3500.0, strength=8.0), radius=0.3,
                location=(-1.0, 9.0, 2.5))
    del globe
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(50), 0, math.radians(30))
    scene.collection.objects.link(sun)
    area = bpy.data.objects.new("Area", bpy.data.lights.new("Area", "AREA"))
    area.data.energy = 400.0
    area.data.size = 3.0
    area.location = (3.0, 2.0, 5.0)
    scene.collection.objects.link(area)

    cam = kit.add_camera(location=(0.0, -6.0, 1.6), rotation=(math.radians(85), 0.0, 0.0),
                         lens=50.0)
    s = cam.starbow
    s.velocity_mode = "VIEW"
    s.exposure = -4.0  # the searchlight brightens the view ahead
    scene.frame_start, scene.frame_end = 1, (1 if shot == "single" else frames)
    if shot == "single":
        s.speed = 0.9
    elif shot == "moving":
        s.speed = 0.5
        for f, y in ((1, -6.0), (frames, -6.0 + 0.5 * (frames - 1))):
            cam.location.y = y
            cam.keyframe_insert("location", index=1, frame=f)
    else:
        for f, b in ((1, 0.0), (frames, 0.9)):
            s.speed = b
            cam.keyframe_insert("starbow.speed", frame=f)
    if shot == "movers":
        ball = next(o for o in scene.objects if o.name.startswith("Sphere1"))
        ball.starbow.velocity = (0.5, 0.0, 0.0)
    path = os.path.join(folder, f"{shot}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


# ------------------------------------------------------------------------------ the runs

def frames_of(args, shot):
    """The frames a shot renders."""
    return 1 if shot == "single" else args.eevee_frames if shot == "eevee" else args.frames


def variant_args(variant):
    """The command line of a run label: a variant, or ``full-<N>`` (``--face-size N``)."""
    if variant.startswith("full-"):
        return ["--capture", "full", "--face-size", variant.split("-", 1)[1]]
    return {"default": [], "direct": ["--method", "direct"], "full": ["--capture", "full"],
            "adaptive": ["--capture", "adaptive"]}[variant]


def labels(variants, fixed_faces):
    """The runs' labels: ``full-N`` once per ``--fixed-face`` size."""
    out = []
    for v in variants:
        out += [f"full-{n}" for n in fixed_faces] if v == "full-N" else [v]
    return out


def frame_error(path, reference):
    """Mean absolute difference of two 8-bit images, in [0, 1] (None without both)."""
    if not (path and reference and os.path.exists(path) and os.path.exists(reference)):
        return None
    import numpy as np
    from PIL import Image

    a = np.asarray(Image.open(path).convert("RGB"), dtype=float) / 255.0
    b = np.asarray(Image.open(reference).convert("RGB"), dtype=float) / 255.0
    return float(np.abs(a - b).mean()) if a.shape == b.shape else None


def run_one(blend, shot, variant, frames, timeout, keep=None):
    """One whole process in a fresh folder; returns a dict (seconds, what its log says).
    ``keep``: copy its first frame there (for :func:`frame_error`)."""
    with tempfile.TemporaryDirectory(prefix=f"starbow-bench-defaults-{shot}-") as d:
        copy = os.path.join(d, os.path.basename(blend))
        shutil.copy(blend, copy)
        last = frames
        out = os.path.join(d, "out", "f_####.png")
        if variant == "plain":
            cmd = [sys.executable, "-c", PLAIN, copy, out, "1", str(last)]
        else:
            cmd = [*CLI, "render", copy, "--output", out, "--frames", f"1-{last}",
                   *variant_args(variant)]
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"status": "timeout", "seconds": None}
        seconds = time.perf_counter() - t0
        if p.returncode:
            tail = p.stderr.strip().splitlines()[-1:] or ["?"]
            return {"status": "failed", "seconds": seconds, "error": tail[0]}
        log = p.stderr
        if keep:
            os.makedirs(os.path.dirname(keep), exist_ok=True)
            shutil.copy(out.replace("####", "0001"), keep)
        plan = [ln[ln.index("plan: "):] for ln in log.splitlines() if re.search(r"\bplan: ", ln)]
        return {"status": "ok", "seconds": seconds, "cached_frames": log.count("cached map"),
                "plan": plan[0] if plan else None,
                "warnings": [ln for ln in log.splitlines() if "warning:" in ln
                             and "face" in ln][:2]}


def summarise(runs, shots, variants):
    table = {}
    for shot in shots:
        row = {}
        for v in variants:
            rs = [r for r in runs if r["shot"] == shot and r["variant"] == v]
            ok = [r["seconds"] for r in rs if r["status"] == "ok"]
            if not rs:
                continue
            row[v] = {"median": statistics.median(ok) if ok else None,
                      "runs": [r["seconds"] for r in rs],
                      "status": "ok" if len(ok) == len(rs) else
                      next(r["status"] for r in rs if r["status"] != "ok"),
                      "plan": next((r.get("plan") for r in rs if r.get("plan")), None),
                      "cached_frames": max((r.get("cached_frames", 0) for r in rs), default=0),
                      "warnings": next((r["warnings"] for r in rs if r.get("warnings")), [])}
        plain = row.get("plain", {}).get("median")
        fixed = [row[v]["median"] for v in row if v not in ("plain", "default")
                 and row[v]["median"] is not None]
        best = min(fixed) if fixed else None
        for v, e in row.items():
            m = e["median"]
            e["vs_plain"] = m / plain if m and plain else None
            e["vs_best_fixed"] = m / best if m and best else None
        table[shot] = row
    return table


def chart(table, path, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shots = list(table)
    variants = [v for v in dict.fromkeys(k for s in shots for k in table[s]) if v != "plain"]
    fig, ax = plt.subplots(figsize=(10, 4.8))
    width = 0.8 / max(1, len(variants))
    for k, v in enumerate(variants):
        xs, ys = [], []
        for i, s in enumerate(shots):
            e = table[s].get(v)
            if e and e["vs_plain"]:
                xs.append(i + (k - (len(variants) - 1) / 2) * width)
                ys.append(e["vs_plain"])
        bars = ax.bar(xs, ys, width, label=v, edgecolor="black" if v == "default" else None,
                      linewidth=1.5 if v == "default" else 0)
        if v == "default":
            for b, y in zip(bars, ys):
                ax.text(b.get_x() + b.get_width() / 2, y, f"{y:.2g}", ha="center",
                        va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(shots)))
    ax.set_xticklabels(shots)
    ax.set_ylabel("wall time / plain Blender render (log)")
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", nargs=2, type=int, default=(256, 144), metavar=("W", "H"))
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples")
    ap.add_argument("--eevee-samples", type=int, default=4)
    ap.add_argument("--single-size", nargs=2, type=int, default=(480, 270), metavar=("W", "H"))
    ap.add_argument("--single-samples", type=int, default=32)
    ap.add_argument("--frames", type=int, default=4, help="frames of the animated shots")
    ap.add_argument("--eevee-frames", type=int, default=3)
    ap.add_argument("--fixed-face", type=int, nargs="+", default=[256],
                    help="the full-N variant's faces (one run per size: full-256, ...)")
    ap.add_argument("--accuracy", type=int, default=0, metavar="FACE",
                    help="also the error of each run's first frame (mean |Δ| of the 8-bit "
                         "image) against a --face-size FACE render of it (shots at rest: "
                         "frame 1 is at β = 0, which every frame's map must serve)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--shots", nargs="+", choices=SHOTS, default=list(SHOTS))
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--run-timeout", type=float, default=1200.0)
    ap.add_argument("--slow", nargs="*", default=list(SLOW), metavar="SHOT:VARIANT",
                    help="runs made in the first round only (long, and not what this "
                         "benchmark compares: a capture per frame at each frame's face size)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--chart", default=None)
    ap.add_argument("--build", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.build:  # the child that builds the scenes (bpy, the add-on registered)
        from starbow.addon.app.session import start_bpy

        start_bpy()
        for shot in args.shots:
            single = shot == "single"
            build(args.build, shot, args.single_size if single else args.size,
                  args.single_samples if single else args.samples, frames_of(args, shot),
                  args.eevee_samples)
        return 0
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="starbow-bench-defaults-") as scenes:
        subprocess.run([sys.executable, os.path.abspath(__file__), "--build", scenes,
                        "--size", *map(str, args.size), "--samples", str(args.samples),
                        "--single-size", *map(str, args.single_size),
                        "--single-samples", str(args.single_samples),
                        "--eevee-samples", str(args.eevee_samples), "--frames",
                        str(args.frames), "--eevee-frames", str(args.eevee_frames),
                        "--shots", *args.shots], check=True,
                       capture_output=True)
        runs = []
        kept = os.path.join(scenes, "first-frames")
        for rnd in range(args.repeats):
            for shot in args.shots:
                for v in labels(args.variants, args.fixed_face):
                    if v == "direct" and shot == "eevee":
                        continue
                    if rnd > 0 and f"{shot}:{v}" in args.slow:
                        continue
                    keep = os.path.join(kept, shot, f"{v}.png") if rnd == 0 else None
                    r = run_one(os.path.join(scenes, f"{shot}.blend"), shot, v,
                                frames_of(args, shot), args.run_timeout, keep)
                    r.update(shot=shot, variant=v, round=rnd)
                    runs.append(r)
                    secs = "—" if r["seconds"] is None else f"{r['seconds']:.1f} s"
                    print(f"round {rnd + 1} {shot:7s} {v:9s} {r['status']:7s} {secs}"
                          f"{'  ' + r['plan'] if r.get('plan') else ''}", flush=True)
        errors = {}
        if args.accuracy:
            for shot in args.shots:
                if shot not in ("rest", "eevee"):
                    continue
                ref = os.path.join(kept, shot, "reference.png")
                run_one(os.path.join(scenes, f"{shot}.blend"), shot, f"full-{args.accuracy}",
                        1, args.run_timeout * 4, ref)
                errors[shot] = {v: frame_error(os.path.join(kept, shot, f"{v}.png"), ref)
                                for v in labels(args.variants, args.fixed_face)
                                if v != "plain"}
                print(f"{shot}: frame 1's mean |Δ| against --face-size {args.accuracy}: "
                      + ", ".join(f"{v} {e:.4f}" for v, e in errors[shot].items()
                                  if e is not None), flush=True)
    table = summarise(runs, args.shots, labels(args.variants, args.fixed_face))
    for shot, errs in errors.items():
        for v, e in errs.items():
            if v in table.get(shot, {}):
                table[shot][v]["frame1_error"] = e
    print(f"\nsingle: {args.single_size[0]}×{args.single_size[1]}, {args.single_samples} spp; "
          f"others: {args.size[0]}×{args.size[1]}, {args.samples} spp (Eevee "
          f"{args.eevee_samples}), {args.frames} frames; medians of {args.repeats}; "
          "× plain render / × best fixed")
    for shot, row in table.items():
        cells = []
        for v, e in row.items():
            if e["median"] is None:
                cells.append(f"{v} {e['status']}")
                continue
            rel = f" ×{e['vs_plain']:.2f}" if e["vs_plain"] else ""
            best = f"/{e['vs_best_fixed']:.2f}" if e["vs_best_fixed"] and v != "plain" else ""
            cells.append(f"{v} {e['median']:.1f} s{rel}{best}")
        print(f"{shot:7s} ({frames_of(args, shot)} fr): " + " | ".join(cells))
        if row.get("default", {}).get("plan"):
            print(f"          default's plan: {row['default']['plan']}")
    data = {"schema": 1, "config": {k: v for k, v in vars(args).items() if k != "build"},
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "load_before": os.getloadavg()},
            "runs": runs, "table": table, "wall_time": time.perf_counter() - t_start}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(data, f, indent=1)
    if args.chart:
        chart(table, args.chart,
              f"single: 1 frame, {args.single_size[0]}×{args.single_size[1]}, "
              f"{args.single_samples} spp; others: {args.frames} frames (Eevee "
              f"{args.eevee_frames}), "
              f"{args.size[0]}×{args.size[1]}, {args.samples} spp (Eevee "
              f"{args.eevee_samples}); medians of {args.repeats}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
