# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the "Starbow Lens" composite's time goes, stage by stage, on the CPU compositor.

Builds the lens of ``benchmarks/bench_lens.py`` (1920 × 1080 from 4096 × 2048 maps, 3 bases,
cross terms where flagged, effects All) several times, each copy cut short: its ``Image``
output re-linked to the socket where a stage ends (the camera ray, the rest-frame direction,
the map-frame direction, the maps' UV, the basis reads, the LUT position, the LUT reads), so
the compositor evaluates only what that socket needs.  A stage's reads are summed (one Vector
Math ADD per extra read) so that all of them are evaluated.  The copies are composited
interleaved, round by round (a shared machine's load drifts over all alike), inside the
allocator tuning (``compositor.tuned_allocator``); the first round (cold) is dropped.  Printed:
per copy the median wall and CPU seconds and the lowest CPU seconds (the least disturbed by
other processes), and the CPU each stage adds to the one before it.

Run:  ``.venv/bin/python benchmarks/bench_lens_stages.py [--runs 9] [--json OUT]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

import numpy as np

import bpy  # noqa: E402  (after numpy: bpy pins it)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _util import emit_json, script_args  # noqa: E402
from bench_lens import build_scene, smooth_maps, time_interleaved  # noqa: E402

from starbow.addon.core import lut as lut_mod  # noqa: E402
from starbow.addon.core.camera import CameraModel  # noqa: E402
from starbow.node_groups import images  # noqa: E402


def _basis_reads(group):
    return sorted(n.name for n in group.nodes
                  if n.bl_idname == "CompositorNodeMapUV" and n.name.startswith("Sample "))


def _lut_reads(group):
    return sorted(n.name for n in group.nodes
                  if n.bl_idname == "CompositorNodeMapUV" and n.name.startswith("LUT "))


#: (label, what the output is re-linked to: a node name, a callable giving node names to sum,
#: or None for the whole lens), each stage after the one before it in the table.
STAGES = (
    ("camera ray (Image Coordinates → world ray)", "Camera Ray: Projection Switch"),
    ("+ aberration (d_rest, D)", "Aberration: Rest Direction"),
    ("+ map frame and rotation", "World To Map"),
    ("+ equirectangular UV and window (2 atan2)", "Map UV"),
    ("+ one basis read (Map UV, 4096 × 2048)", "Sample 0"),
    ("+ every basis read", _basis_reads),
    ("rays, aberration, LUT position", "LUT Row UV"),
    ("+ one LUT read (Crop + Map UV)", lambda g: _lut_reads(g)[:1]),
    ("+ every LUT read", _lut_reads),
    ("every read (basis and LUT)", lambda g: _basis_reads(g) + _lut_reads(g)),
    ("+ the arithmetic after the reads: the whole lens", None),
)


def _evaluated(output, group_node):
    """Node kind → how many nodes the group's ``Image`` output (socket ``output``) needs (through a Menu Switch,
    only the item the group node's menu input picks; the Sum nodes of :func:`_cut` left
    out)."""
    counts, seen, todo = {}, set(), [output.links[0].from_node]
    while todo:
        n = todo.pop()
        if n.name in seen:
            continue
        seen.add(n.name)
        if n.bl_idname not in ("NodeGroupOutput", "NodeGroupInput") and \
                not n.name.startswith("Bench Sum"):
            counts[n.bl_idname] = counts.get(n.bl_idname, 0) + 1
        inputs = [s for s in n.inputs if s.is_linked]
        if n.bl_idname == "GeometryNodeMenuSwitch":
            menu = n.inputs["Menu"].links[0].from_socket.name
            inputs = [n.inputs["Menu"], n.inputs[group_node.inputs[menu].default_value]]
        todo += [s.links[0].from_node for s in inputs if s.is_linked]
    return dict(sorted(counts.items()))


def _cut(tree, target):
    """Re-link the lens group's ``Image`` output of ``tree`` to ``target``; the nodes it
    evaluates then (:func:`_evaluated`)."""
    node = next(n for n in tree.nodes if n.bl_idname == "CompositorNodeGroup")
    group = node.node_tree
    if target is None:
        return _evaluated(group.nodes["Group Output"].inputs["Image"], node)
    names = [target] if isinstance(target, str) else target(group)
    out = group.nodes[names[0]].outputs[0]
    for k, name in enumerate(names[1:]):
        add = group.nodes.new("ShaderNodeVectorMath")
        add.name, add.operation = f"Bench Sum {k}", "ADD"
        group.links.new(out, add.inputs[0])
        group.links.new(group.nodes[name].outputs[0], add.inputs[1])
        out = add.outputs[0]
    group.links.new(out, group.nodes["Group Output"].inputs["Image"])
    return _evaluated(group.nodes["Group Output"].inputs["Image"], node)


def _canvas_tree(camera):
    tree = bpy.data.node_groups.new("Bench Stages Canvas", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    img = tree.nodes.new("CompositorNodeImage")
    img.image = images.new_canvas_image(camera.width, camera.height, "Bench Stages Canvas")
    tree.links.new(img.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    return tree


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args(argv)

    maps = smooth_maps(4096, 2048, 3)
    lut = lut_mod.build_lut([1500.0, 5900.0, 12000.0])
    camera = CameraModel(1920, 1080, lens=35.0,
                         rotation=np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float))
    scene = bpy.context.scene
    scene.render.compositor_device = "CPU"
    cross = list(lut.flagged.any(axis=1))
    trees, nodes = {"render() of a canvas-only composite": _canvas_tree(camera)}, {}
    for k, (label, target) in enumerate(STAGES):
        trees[label] = build_scene(maps, camera, (0.0, 0.9, 0.0), lut, "all", cross,
                                   tag=f"stage {k} ")
        nodes[label] = _cut(trees[label], target)
    wall, cpu = time_interleaved(trees, args.runs, lambda key: True)
    results = {"machine": {"cpus": os.cpu_count(), "blender": bpy.app.version_string,
                           "load_average": os.getloadavg()},
               "runs": args.runs, "cross_terms": [bool(c) for c in cross], "stages": {}}
    before = None
    for key in trees:
        row = {"median_wall_s": statistics.median(wall[key][1:]),
               "median_cpu_s": statistics.median(cpu[key][1:]),
               "min_cpu_s": min(cpu[key][1:]), "nodes_evaluated": nodes.get(key)}
        if key.startswith("+") and before is not None:
            row["adds_median_cpu_s"] = row["median_cpu_s"] - before["median_cpu_s"]
        results["stages"][key] = before = row
    emit_json(results, args.json)
    return results


if __name__ == "__main__":
    main(script_args())
