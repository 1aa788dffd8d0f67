# SPDX-License-Identifier: GPL-3.0-or-later
"""Eevee's shader compilations per capture: the full capture, and Live's one face per step.

Counted, not guessed: the script runs itself again in a fresh process with Mesa's shader cache
off and its GLSL dump on (``MESA_SHADER_CACHE_DISABLE=true MESA_GLSL=dump``: every program
Mesa compiles prints one ``shader: MESA_SHADER_FRAGMENT`` block), marks each phase on stderr,
and counts the fragment shaders compiled in each (Blender's own GPU pass cache answers the
rest without compiling).  Phases, on a small Eevee scene (three blackbody emitters, a lit
Principled floor, a world; 32-px faces, 1 sample): a plain render (Eevee's engine shaders and
the scene's materials), a full capture (six faces in one capture session), the same again,
Live's ``capture_steps`` (six sessions, one face each) twice; per phase the wall time and the
compilations.  Mesa's llvmpipe (software GL) only: on a GPU driver the counts may differ.

Run: ``.venv/bin/python benchmarks/bench_eevee_shaders.py [--face 32] [--json FILE]``
(several minutes: with the cache off, the first render compiles every engine shader).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MARK = "STARBOW-BENCH-MARK"


def child(face):
    """The measured process (bpy): prints ``MARK begin|end PHASE seconds`` on stderr."""
    import bpy

    sys.path.insert(0, os.path.join(ROOT, "sample_scenes"))
    import scene_kit
    from starbow.addon.app.session import start_bpy
    from starbow.addon.blender import capture

    start_bpy()
    sc = scene_kit.fresh_scene(engine="BLENDER_EEVEE", resolution=(48, 32), samples=1,
                               factory_settings=True, world="W", world_strength=0.3)
    for i, t in enumerate((3000.0, 5000.0, 9000.0)):
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(2 * i - 2, 5, 0.5))
        bpy.context.active_object.data.materials.append(
            scene_kit.emission_material(f"Emitter {t:.0f}", t, strength=3.0))
    bpy.ops.mesh.primitive_plane_add(size=20, location=(0, 5, -1))
    floor = bpy.data.materials.new("Floor")
    bpy.context.active_object.data.materials.append(floor)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sc.collection.objects.link(sun)
    scene_kit.add_camera()

    def phase(name, fn):
        print(f"{MARK} begin {name}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        fn()
        print(f"{MARK} end {name} {time.perf_counter() - t0:.2f}", file=sys.stderr, flush=True)

    def plain():
        sc.render.filepath = os.path.join(os.environ["BENCH_TMP"], "plain.png")
        bpy.ops.render.render(write_still=True)

    def full():
        capture.capture_radiance_map(sc, face_size=face, samples=1)

    def steps():
        gen = capture.capture_steps(sc, face_size=face, samples=1)
        k = 0
        while True:
            print(f"{MARK} begin step{k + 1}", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            try:
                next(gen)
            except StopIteration:
                print(f"{MARK} end step{k + 1} {time.perf_counter() - t0:.2f}",
                      file=sys.stderr, flush=True)
                return
            print(f"{MARK} end step{k + 1} {time.perf_counter() - t0:.2f}", file=sys.stderr,
                  flush=True)
            k += 1

    phase("plain render", plain)
    phase("full capture", full)
    phase("full capture again", full)
    phase("live capture_steps", steps)
    phase("live capture_steps again", steps)


def count(log):
    """[(phase, seconds, fragment shaders compiled)] from the child's stderr, phases nested
    (a step inside Live's capture counts for both)."""
    out, open_ = [], {}
    for line in log.splitlines():
        if line.startswith(MARK):
            parts = line.split(" ", 3)
            kind, rest = parts[1], " ".join(parts[2:])
            if kind == "begin":
                open_[rest] = 0
            else:
                name, secs = rest.rsplit(" ", 1)
                out.append((name, float(secs), open_.pop(name)))
        elif line.startswith("shader: MESA_SHADER_FRAGMENT"):
            for k in open_:
                open_[k] += 1
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--face", type=int, default=32)
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.face)
        return 0
    import tempfile

    with tempfile.TemporaryDirectory(prefix="starbow-bench-shaders-") as d:
        env = {**os.environ, "MESA_SHADER_CACHE_DISABLE": "true", "MESA_GLSL": "dump",
               "BENCH_TMP": d}
        # One stream, line-buffered (Mesa prints with C stdio), so the marks stay in order.
        cmd = [sys.executable, os.path.abspath(__file__), "--child", "--face", str(args.face)]
        if shutil.which("stdbuf"):
            cmd = ["stdbuf", "-oL", "-eL", *cmd]
        p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    log = p.stdout
    if p.returncode:
        sys.exit(f"the measured process failed: {log[-2000:]}")
    rows = count(log)
    print(f"Eevee through Mesa llvmpipe, {args.face}-px faces, 1 sample; fragment shaders "
          "compiled per phase")
    for name, secs, n in rows:
        print(f"  {name:28s} {secs:8.1f} s  {n:4d} compiled")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"face": args.face, "phases": [
                {"phase": n, "seconds": s, "fragment_shaders": c} for n, s, c in rows],
                "dump_lines": log.count("\n")}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
