# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark the "Starbow Lens" compositor node group on the CPU compositor device.

Times the composite (camera rays, aberration, 3 radiance-map lookups, Doppler LUT) at
1920 × 1080 output from 4096 × 2048 equirectangular maps, excluding file writing, and
separately the write of the result as EXR and PNG.

How the composite is timed without the write: ``bpy.ops.render.render()`` of a compositor-only
scene (no Render Layers node, so Blender skips the scene render) evaluates the compositor and
keeps the result in memory; ``write_still`` is off.  The write is then timed with
``Render Result.save_render()``.  The first render of a session (cold: the images are loaded
into the compositor's cache) is reported apart from the median of the warm ones.

Run:  ``.venv/bin/python benchmarks/bench_lens.py [--runs 7] [--device CPU|GPU] [--json OUT]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time

import numpy as np

import bpy  # noqa: E402  (after numpy: bpy pins it)

from starbow.addon.blender import compat
from starbow.addon.core import lut as lut_mod
from starbow.addon.core import sphere
from starbow.addon.core.camera import CameraModel
from starbow.node_groups import images, lens


def tune_malloc(mmap_max=0, trim_threshold=1 << 62):
    """Keep freed compositor buffers in glibc's heap instead of unmapping them.

    Each compositor buffer of a 1920 × 1080 float RGBA image is ~32 MiB, at glibc's largest
    mmap threshold: by default every one is a fresh ``mmap`` whose pages fault in (and are
    zeroed) one by one, and is unmapped again when freed.  ``mallopt(M_MMAP_MAX, 0)`` serves
    them from the heap instead and a large ``M_TRIM_THRESHOLD`` keeps that memory mapped, so
    the next frame reuses it.  Returns False where it cannot be applied (not glibc).
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(-4, int(mmap_max)) == 1  # M_MMAP_MAX
        ok &= libc.mallopt(-1, ctypes.c_int(min(trim_threshold, 2**31 - 1))) == 1  # M_TRIM
        return bool(ok)
    except (OSError, AttributeError):
        return False


def smooth_maps(width, height, n):
    d = sphere.equirect_directions(width, height).astype(np.float32)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = []
    for k in range(n):
        out.append(np.stack([1 + 0.5 * np.sin(3 * x + 2 * y + k), 1 + 0.5 * np.cos(2 * y - 3 * z),
                             1 + 0.4 * x * z + 0.3 * y + 0.1 * k], axis=-1).astype(np.float32))
    return out


def build_scene(maps, camera, beta, lut, effects, cross_terms=True):
    scene = bpy.context.scene
    group = lens.build_lens_group(len(maps), cross_terms=cross_terms)
    tree = bpy.data.node_groups.get("Bench Compositor")
    if tree is None:
        tree = bpy.data.node_groups.new("Bench Compositor", "CompositorNodeTree")
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    tree.nodes.clear()
    compat.set_compositor_group(scene, tree)
    node = tree.nodes.new("CompositorNodeGroup")
    node.node_tree = group
    for j, m in enumerate(maps):
        img = tree.nodes.new("CompositorNodeImage")
        name = f"Bench Map {j}"
        img.image = bpy.data.images.get(name) or images.new_float_image(name, m)
        tree.links.new(img.outputs[0], node.inputs[f"Basis {j}"])
    canvas = tree.nodes.new("CompositorNodeImage")
    canvas.image = images.new_canvas_image(camera.width, camera.height, "Bench Canvas")
    tree.links.new(canvas.outputs[0], node.inputs["Canvas"])
    lut_node = tree.nodes.new("CompositorNodeImage")
    lut_node.image = bpy.data.images.get("Bench LUT") or images.new_lut_image(lut, "Bench LUT")
    tree.links.new(lut_node.outputs[0], node.inputs["LUT"])
    lens.set_lens_inputs(node, lens.lens_inputs(camera, beta, lut, effects))
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(node.outputs["Image"], out.inputs[0])
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = camera.width, camera.height, 100
    return scene


def _cpu_s():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def time_renders(scene, runs):
    """Wall and process-CPU seconds of ``runs`` composites (no file written)."""
    wall, cpu = [], []
    for _ in range(runs):
        c = _cpu_s()
        t = time.perf_counter()
        bpy.ops.render.render()
        wall.append(time.perf_counter() - t)
        cpu.append(_cpu_s() - c)
    return wall, cpu


def _baseline(camera, runs):
    """The fixed cost of a compositor-only render() at this size: canvas → output."""
    scene = bpy.context.scene
    tree = bpy.data.node_groups.new("Bench Baseline", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    img = tree.nodes.new("CompositorNodeImage")
    img.image = images.new_canvas_image(camera.width, camera.height, "Bench Baseline Canvas")
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(img.outputs[0], out.inputs[0])
    compat.set_compositor_group(scene, tree)
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = camera.width, camera.height, 100
    wall, cpu = time_renders(scene, runs + 1)
    return {"median_warm_s": statistics.median(wall[1:]), "min_warm_s": min(wall[1:]),
            "median_cpu_s": statistics.median(cpu[1:]), "runs": runs}


def time_writes(scene, runs, folder):
    res = {}
    result = bpy.data.images["Render Result"]
    for fmt, ext, depth in (("OPEN_EXR", "exr", "32"), ("OPEN_EXR", "exr", "16"),
                            ("PNG", "png", "8")):
        s = scene.render.image_settings
        s.file_format = fmt
        s.color_depth = depth
        if fmt == "OPEN_EXR":
            s.exr_codec = "ZIP"
        path = os.path.join(folder, f"bench_{depth}.{ext}")
        ts = []
        for _ in range(runs):
            t = time.perf_counter()
            result.save_render(filepath=path, scene=scene)
            ts.append(time.perf_counter() - t)
        res[f"{fmt} {depth}-bit"] = {"median_s": statistics.median(ts),
                                     "bytes": os.path.getsize(path)}
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--device", default="CPU", choices=("CPU", "GPU"))
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--map-width", type=int, default=4096)
    ap.add_argument("--bases", type=int, default=3)
    ap.add_argument("--json", help="write the results to this JSON file")
    ap.add_argument("--mallopt", action="store_true",
                    help="keep freed buffers in the heap (see tune_malloc)")
    args = ap.parse_args(argv)

    tuned = tune_malloc() if args.mallopt else False
    t0 = time.perf_counter()
    maps = smooth_maps(args.map_width, args.map_width // 2, args.bases)
    temps = [1500.0, 5900.0, 12000.0, 3000.0, 25000.0][: args.bases]
    lut = lut_mod.build_lut(temps)
    t_setup = time.perf_counter() - t0

    camera = CameraModel(args.width, args.height, lens=35.0,
                         rotation=np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float))
    beta = (0.0, 0.9, 0.0)
    bpy.context.scene.render.compositor_device = args.device
    results = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "blender": bpy.app.version_string, "device": args.device,
                    "mallopt": tuned},
        "output": [args.width, args.height],
        "map": [args.map_width, args.map_width // 2],
        "bases": args.bases,
        "lut_size": lut.size,
        "setup_s (maps + LUT in numpy)": t_setup,
        "cases": {},
    }
    with tempfile.TemporaryDirectory() as folder:
        results["cases"]["baseline: render() of a canvas-only composite"] = _baseline(camera,
                                                                                     args.runs)
        for label, effects, cross in (("all, cross terms on every basis", "all", True),
                                      ("all, cross terms where flagged", "all",
                                       list(lut.flagged.any(axis=1))),
                                      ("geometry only", "geometry", True)):
            scene = build_scene(maps, camera, beta, lut, effects, cross)
            wall, cpu = time_renders(scene, args.runs + 1)
            results["cases"][label] = {"cold_s": wall[0],
                                       "median_warm_s": statistics.median(wall[1:]),
                                       "min_warm_s": min(wall[1:]),
                                       "median_cpu_s": statistics.median(cpu[1:]),
                                       "runs": len(wall) - 1}
        results["write"] = time_writes(scene, 3, folder)
    json.dump(results, sys.stdout, indent=2)
    print()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
