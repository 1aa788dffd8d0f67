# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmark the spectral RGB model's cost in the compositor: tint against spectral.

Times the composite of the "Starbow Lens" (3 bases, the default 6504 K one in the middle, from
4096 × 2048 maps) and of the direct method's "Starbow Doppler" group (3 rendered channels) at
1920 × 1080 on the chosen compositor device, in one Blender session, side by side:

* ``plain``: the group built without the spectral block (``rgb_basis=None``), what the tint
  model renders with (:func:`starbow.addon.blender.frame.rgb_choice`);
* ``menu Tint``: the group with the block, its *RGB Model* menu on Tint (what a user gets by
  switching the menu in a set-up compositor; shows whether the compositor skips the unused
  branch);
* ``menu Spectral``: the spectral model.

With ``--baseline REV`` the same cases of the groups as they were at git revision ``REV``
(imported from ``git archive``, each fed its own LUT image layout) run in the same rounds:
before/after in one process.

Each case: one cold render, then the median of ``--runs`` warm ones, composite only (no file
written: ``bpy.ops.render.render()`` of a compositor-only scene, as ``bench_lens.py``), inside
the allocator tuning every Starbow composite gets (``compositor.tuned_allocator``;
``--no-tuning``: without; the baseline's without, as it composited, unless
``--baseline-tuned``); the cases are interleaved round by round, so a shared machine's load
drifts over all of them alike.  Wall and process CPU seconds (both threads) are reported;
ratios are of the wall medians, against ``plain`` of the same group (and of the baseline's
same case).

Run:  ``.venv/bin/python benchmarks/bench_rgb_model.py [--runs 7] [--device CPU|GPU]
[--groups lens doppler] [--baseline REV [--baseline-tuned]] [--no-tuning] [--json OUT]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import time
from types import SimpleNamespace

import numpy as np

import bpy  # noqa: E402  (after numpy: bpy pins it)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _util import cpu_seconds, import_revision  # noqa: E402

from starbow.addon.blender import compat, compositor  # noqa: E402
from starbow.addon.core import lut as lut_mod  # noqa: E402
from starbow.addon.core import rgb_model, sphere  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
from starbow.node_groups import doppler, images, lens  # noqa: E402

CURRENT = SimpleNamespace(tag="", lens=lens, doppler=doppler, images=images)

T0 = 6504.0


def coloured_maps(width, height, n, seed=0):
    """Smooth, saturated colours (the spectral term's work does not depend on the content)."""
    d = sphere.equirect_directions(width, height).astype(np.float32)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return [np.stack([0.5 + 0.45 * np.sin(5 * x + 3 * y + k), 0.5 + 0.45 * np.cos(4 * y - 5 * z),
                      0.5 + 0.45 * np.sin(3 * z * x + 2 * k)], axis=-1).astype(np.float32)
            for k in range(n)]


def _tree(name):
    tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    return tree


def _image_node(tree, name, make):
    n = tree.nodes.new("CompositorNodeImage")
    n.image = bpy.data.images.get(name) or make()
    if n.image.name != name:
        n.image.name = name
    return n.outputs[0]


def revision_modules(rev):
    """The lens, Doppler and images modules of git revision ``rev``."""
    import importlib

    pkg = import_revision(rev).__name__
    return SimpleNamespace(tag="base ", **{m: importlib.import_module(f"{pkg}.node_groups.{m}")
                                           for m in ("lens", "doppler", "images")})


def build(kind, case, maps, chans, camera, beta, lut, table, mods=CURRENT):
    """A compositor tree running the ``kind`` group ('lens' | 'doppler') in ``case``, built by
    the modules ``mods`` (this checkout's, or a baseline's: :func:`revision_modules`)."""
    scene = bpy.context.scene
    tag = mods.tag
    tree = _tree(f"Bench {tag}{kind} {case}")
    j = lut.temperatures.tolist().index(T0)
    rgb_basis = None if case == "plain" else j
    cross = list(lut.flagged.any(axis=1))
    node = tree.nodes.new("CompositorNodeGroup")
    if kind == "lens":
        node.node_tree = mods.lens.build_lens_group(len(maps), name=f"Bench {tag}Lens {case}",
                                                    cross_terms=cross, rgb_basis=rgb_basis)
        for k, m in enumerate(maps):
            tree.links.new(_image_node(tree, f"Bench Map {k}",
                                       lambda m=m, k=k: images.new_float_image("x", m)),
                           node.inputs[f"Basis {k}"])
        tree.links.new(_image_node(tree, "Bench Canvas", lambda: images.new_canvas_image(
            camera.width, camera.height)), node.inputs["Canvas"])
    else:
        node.node_tree = mods.doppler.build_doppler_group(
            len(chans), name=f"Bench {tag}Doppler {case}", cross_terms=cross,
            rgb_basis=rgb_basis)
        for k, c in enumerate(chans):
            tree.links.new(_image_node(tree, f"Bench Channel {k}",
                                       lambda c=c: images.new_float_image("x", c)),
                           node.inputs[f"Basis {k}"])
    tree.links.new(_image_node(tree, f"Bench {tag}LUT",
                               lambda: mods.images.new_lut_image(lut, "x")),
                   node.inputs["LUT"])
    model = "tint" if case == "menu Tint" else "spectral"
    if rgb_basis is not None:
        tree.links.new(_image_node(tree, f"Bench {tag}RGB Table",
                                   lambda: mods.images.new_rgb_table_image(table, "x")),
                       node.inputs["RGB Table"])
    values = mods.lens.lens_inputs(camera, beta, lut, "all",
                                   rgb_table=table if rgb_basis is not None else None,
                                   rgb_model=model)
    if kind == "doppler":
        values.pop("Interpolation")
    mods.lens.set_lens_inputs(node, values)
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(node.outputs["Image"], out.inputs[0])
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = camera.width, camera.height, 100
    return tree


def time_interleaved(trees, runs, tuning=True):
    """Composite each tree in turn, ``runs + 1`` rounds (the first one cold), so that the load
    of a shared machine drifts over every case alike; wall and CPU seconds per tree.
    ``tuning``: whether to composite inside ``compositor.tuned_allocator``, or a function of
    the case's name saying so."""
    scene = bpy.context.scene
    wall = {k: [] for k in trees}
    cpu = {k: [] for k in trees}
    tuned = tuning if callable(tuning) else (lambda key: tuning)
    for _ in range(runs + 1):
        for key, tree in trees.items():
            compat.set_compositor_group(scene, tree)
            c = cpu_seconds()
            t = time.perf_counter()
            with compositor.tuned_allocator() if tuned(key) else contextlib.nullcontext():
                bpy.ops.render.render()
            wall[key].append(time.perf_counter() - t)
            cpu[key].append(cpu_seconds() - c)
    return {k: {"cold_s": w[0], "median_warm_s": statistics.median(w[1:]),
                "min_warm_s": min(w[1:]), "median_cpu_s": statistics.median(cpu[k][1:]),
                "runs": runs} for k, w in wall.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--device", default="CPU", choices=("CPU", "GPU"))
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--map-width", type=int, default=4096)
    ap.add_argument("--groups", nargs="+", default=["lens", "doppler"],
                    choices=("lens", "doppler"))
    ap.add_argument("--cases", nargs="+", default=["plain", "menu Tint", "menu Spectral"],
                    choices=("plain", "menu Tint", "menu Spectral"))
    ap.add_argument("--baseline", metavar="REV",
                    help="also time the groups of this git revision, interleaved")
    ap.add_argument("--no-tuning", action="store_true",
                    help="composite without compositor.tuned_allocator")
    ap.add_argument("--baseline-tuned", action="store_true",
                    help="composite the baseline inside the tuning too (default: as it was, "
                         "without)")
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args(argv)

    lut = lut_mod.build_lut([1500.0, T0, 12000.0])
    table = rgb_model.load_table(lut.working_space)
    maps = coloured_maps(args.map_width, args.map_width // 2, 3)
    chans = coloured_maps(args.width, args.height, 3, seed=1) if "doppler" in args.groups \
        else []
    chans = [c[: args.height, : args.width] for c in chans]
    camera = CameraModel(args.width, args.height, lens=35.0,
                         rotation=np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float))
    beta = (0.0, 0.6, 0.0)
    bpy.context.scene.render.compositor_device = args.device
    base = revision_modules(args.baseline) if args.baseline else None
    res = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                       "blender": bpy.app.version_string, "device": args.device,
                       "load_average": os.getloadavg(), "tuning": not args.no_tuning,
                       "baseline_tuning": args.baseline_tuned},
           "output": [args.width, args.height], "map": [args.map_width, args.map_width // 2],
           "bases": 3, "beta": beta, "baseline": args.baseline, "cases": {}}
    print(f"Blender {bpy.app.version_string}, {args.device} compositor, {os.cpu_count()} CPUs "
          f"(load {os.getloadavg()[0]:.1f}), {args.width}×{args.height}, median of {args.runs} "
          f"warm composites{'' if args.no_tuning else ', allocator tuned'}", flush=True)
    for kind in args.groups:
        trees = {c: build(kind, c, maps, chans, camera, beta, lut, table) for c in args.cases}
        if base is not None:
            trees.update({f"base {c}": build(kind, c, maps, chans, camera, beta, lut, table,
                                             base) for c in args.cases})
        times = time_interleaved(trees, args.runs, tuning=lambda key: not args.no_tuning and (
            args.baseline_tuned or not key.startswith("base ")))
        for case in trees:
            t = times[case]
            ref = "base plain" if case.startswith("base ") else "plain"
            if ref in times:
                t["ratio_to_plain"] = t["median_warm_s"] / times[ref]["median_warm_s"]
            if not case.startswith("base ") and f"base {case}" in times:
                t["ratio_to_baseline"] = t["median_warm_s"] / times[f"base {case}"]["median_warm_s"]
                t["cpu_ratio_to_baseline"] = (t["median_cpu_s"]
                                              / times[f"base {case}"]["median_cpu_s"])
            res["cases"][f"{kind}: {case}"] = t
            extra = "".join(f"  {k.replace('_', ' ')} {t[k]:.2f}" for k in
                            ("ratio_to_plain", "ratio_to_baseline", "cpu_ratio_to_baseline")
                            if k in t)
            print(f"  {kind:8s} {case:19s} {t['median_warm_s']:.3f} s (cold {t['cold_s']:.3f} s,"
                  f" min {t['min_warm_s']:.3f} s, CPU {t['median_cpu_s']:.3f} s){extra}",
                  flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
