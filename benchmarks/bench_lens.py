# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark the "Starbow Lens" compositor node group on the CPU compositor device.

Times the composite (camera rays, aberration, 3 radiance-map lookups, Doppler LUT) at
1920 × 1080 output from 4096 × 2048 equirectangular maps, excluding file writing, and
separately the write of the result as EXR and PNG.

How the composite is timed without the write: ``bpy.ops.render.render()`` of a compositor-only
scene (no Render Layers node, so Blender skips the scene render) evaluates the compositor and
keeps the result in memory; ``write_still`` is off.  The write is then timed with
``Render Result.save_render()``.  The first render of a session (cold: the images are loaded
into the compositor's cache) is reported apart from the median of the warm ones, with the
process's CPU seconds (both compositor threads).  Renders run inside the allocator tuning
every Starbow composite gets (``compositor.tuned_allocator``; ``--no-tuning``: without).
With ``--baseline REV`` the cases of the lens as it was at git revision ``REV`` (its own LUT
image) run interleaved with this checkout's, round by round, without the tuning (as that
revision composited; ``--baseline-tuned``: with).

Run:  ``.venv/bin/python benchmarks/bench_lens.py [--runs 7] [--device CPU|GPU]
[--baseline REV [--baseline-tuned]] [--no-tuning] [--json OUT]``
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

import bpy  # noqa: E402  (after numpy: bpy pins it)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _util import cpu_seconds, emit_json, import_revision, script_args  # noqa: E402

from starbow.addon.blender import compat, compositor  # noqa: E402
from starbow.addon.core import lut as lut_mod  # noqa: E402
from starbow.addon.core import sphere  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
from starbow.node_groups import images, lens  # noqa: E402


def smooth_maps(width, height, n):
    d = sphere.equirect_directions(width, height).astype(np.float32)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = []
    for k in range(n):
        out.append(np.stack([1 + 0.5 * np.sin(3 * x + 2 * y + k), 1 + 0.5 * np.cos(2 * y - 3 * z),
                             1 + 0.4 * x * z + 0.3 * y + 0.1 * k], axis=-1).astype(np.float32))
    return out


def build_scene(maps, camera, beta, lut, effects, cross_terms=True, lens_mod=lens,
                images_mod=images, tag=""):
    """A compositor-only tree running the lens of ``lens_mod`` (this checkout's or a
    baseline's, fed its own LUT image layout by ``images_mod``); returns it."""
    scene = bpy.context.scene
    group = lens_mod.build_lens_group(len(maps), name=f"Bench {tag}Lens {effects} {cross_terms}",
                                      cross_terms=cross_terms)
    tree = bpy.data.node_groups.new(f"Bench {tag}Compositor", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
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
    lut_name = f"Bench {tag}LUT"
    lut_node.image = bpy.data.images.get(lut_name) or images_mod.new_lut_image(lut, lut_name)
    tree.links.new(lut_node.outputs[0], node.inputs["LUT"])
    lens_mod.set_lens_inputs(node, lens_mod.lens_inputs(camera, beta, lut, effects))
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(node.outputs["Image"], out.inputs[0])
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = camera.width, camera.height, 100
    return tree


def _render(tuned):
    with compositor.tuned_allocator() if tuned else contextlib.nullcontext():
        bpy.ops.render.render()


def time_renders(scene, runs, tuned=True):
    """Wall and process-CPU seconds of ``runs`` composites (no file written)."""
    wall, cpu = [], []
    for _ in range(runs):
        c = cpu_seconds()
        t = time.perf_counter()
        _render(tuned)
        wall.append(time.perf_counter() - t)
        cpu.append(cpu_seconds() - c)
    return wall, cpu


def time_interleaved(trees, runs, tuned):
    """``runs + 1`` rounds of one composite of each tree (the first cold); ``tuned(key)``:
    inside the allocator tuning.  Wall and CPU seconds per tree."""
    scene = bpy.context.scene
    wall = {k: [] for k in trees}
    cpu = {k: [] for k in trees}
    for _ in range(runs + 1):
        for key, tree in trees.items():
            compat.set_compositor_group(scene, tree)
            c = cpu_seconds()
            t = time.perf_counter()
            _render(tuned(key))
            wall[key].append(time.perf_counter() - t)
            cpu[key].append(cpu_seconds() - c)
    return wall, cpu


def _baseline(camera, runs, tuned=True):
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
    wall, cpu = time_renders(scene, runs + 1, tuned)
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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--device", default="CPU", choices=("CPU", "GPU"))
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--map-width", type=int, default=4096)
    ap.add_argument("--bases", type=int, default=3)
    ap.add_argument("--baseline", metavar="REV",
                    help="also time the lens of this git revision, interleaved")
    ap.add_argument("--baseline-tuned", action="store_true",
                    help="composite the baseline inside the allocator tuning too")
    ap.add_argument("--no-tuning", action="store_true",
                    help="composite without compositor.tuned_allocator")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args(argv)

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
                    "load_average": os.getloadavg(), "tuning": not args.no_tuning},
        "output": [args.width, args.height],
        "map": [args.map_width, args.map_width // 2],
        "bases": args.bases,
        "lut_size": lut.size,
        "baseline": args.baseline,
        "setup_s (maps + LUT in numpy)": t_setup,
        "cases": {},
    }
    base = None
    if args.baseline:
        pkg = import_revision(args.baseline).__name__
        base = (importlib.import_module(f"{pkg}.node_groups.lens"),
                importlib.import_module(f"{pkg}.node_groups.images"))

    def tuned(key):
        return not args.no_tuning and (args.baseline_tuned or not key.startswith("base "))

    with tempfile.TemporaryDirectory() as folder:
        results["cases"]["baseline: render() of a canvas-only composite"] = _baseline(
            camera, args.runs, not args.no_tuning)
        trees = {}
        for label, effects, cross in (("all, cross terms on every basis", "all", True),
                                      ("all, cross terms where flagged", "all",
                                       list(lut.flagged.any(axis=1))),
                                      ("geometry only", "geometry", True)):
            trees[label] = build_scene(maps, camera, beta, lut, effects, cross)
            if base is not None:
                trees[f"base {label}"] = build_scene(maps, camera, beta, lut, effects, cross,
                                                     *base, tag="base ")
        wall, cpu = time_interleaved(trees, args.runs, tuned)
        for key in trees:
            case = {"cold_s": wall[key][0], "median_warm_s": statistics.median(wall[key][1:]),
                    "min_warm_s": min(wall[key][1:]),
                    "median_cpu_s": statistics.median(cpu[key][1:]), "runs": args.runs,
                    "tuned": tuned(key)}
            if f"base {key}" in trees:
                b = f"base {key}"
                case["ratio_to_baseline"] = case["median_warm_s"] / statistics.median(
                    wall[b][1:])
                case["cpu_ratio_to_baseline"] = case["median_cpu_s"] / statistics.median(
                    cpu[b][1:])
            results["cases"][key] = case
        compat.set_compositor_group(bpy.context.scene, trees["geometry only"])
        _render(not args.no_tuning)
        results["write"] = time_writes(bpy.context.scene, 3, folder)
    emit_json(results, args.json)
    return results


if __name__ == "__main__":
    main(script_args())
