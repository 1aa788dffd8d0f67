# SPDX-License-Identifier: GPL-3.0-or-later
"""Print a deterministic description of every node group Starbow builds, for "no behaviour
change" checks of refactors: run it before and after, and ``diff`` the two outputs.

Each group (the lens and Doppler groups in their configurations: 1-4 bases, cross terms, the RGB
panel, the varying-temperature panel; the sub-groups they use) is written as its interface, its
nodes (type, name, every input's default value and every property that differs from a new
node's) and its links, sorted, so that equal trees print equal text.  Then the compositor trees
built around them: the trees Set Up Relativistic Compositor builds (in several configurations,
with their images, drivers, node positions and what they set on the scene, and what removing
them leaves), the camera-motion keys set-up makes, a frame's lens compositor
(``compositor.lens_compositor``), and the names of the radiance-map files::

    .venv/bin/python tools/snapshot_trees.py > before.txt
    ... refactor ...
    .venv/bin/python tools/snapshot_trees.py > after.txt && diff before.txt after.txt

Each of the two parts (the groups; the compositors) ends with a line holding its SHA-256;
``--groups-only`` prints the first part alone.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile

import bpy
import numpy as np

from starbow.node_groups import doppler, lens

CONFIGS = [
    dict(n_basis=1), dict(n_basis=3), dict(n_basis=2, cross_terms=[True, False]),
    dict(n_basis=2, rgb_basis=1), dict(n_basis=3, rgb_basis=0, varying=True),
    dict(n_basis=1, varying=True),
]


def _value(v):
    if isinstance(v, str):
        return repr(v)
    try:
        return repr(tuple(round(float(x), 9) for x in v))
    except (TypeError, ValueError):
        pass
    if isinstance(v, float):
        return repr(round(v, 9))
    if isinstance(v, bpy.types.ID):
        return f"<{type(v).__name__} {v.name}>"
    return repr(v)


def describe(tree):
    lines = [f"tree {tree.name} ({tree.bl_idname})"]
    for item in tree.interface.items_tree:
        kind = getattr(item, "in_out", "PANEL")
        extra = ""
        if hasattr(item, "default_value"):
            extra = f" default={_value(item.default_value)}"
        lines.append(f"  iface {kind} {item.name} {getattr(item, 'socket_type', '')}{extra}")
    for node in sorted(tree.nodes, key=lambda n: n.name):
        lines.append(f"  node {node.name} {node.bl_idname} label={node.label!r}")
        for p in node.bl_rna.properties:
            if p.identifier in {"rna_type", "name", "label", "location", "width", "height",
                                "dimensions", "select", "location_absolute", "warning_propagation"}:
                continue
            if p.type in {"POINTER", "COLLECTION"} and p.identifier != "node_tree":
                continue
            if p.identifier in {"layer", "view"} and node.bl_idname == "CompositorNodeImage" \
                    and getattr(node.image, "type", None) != "MULTILAYER":
                continue  # no such menu (reading it makes Blender print a warning)
            try:
                val = getattr(node, p.identifier)
            except AttributeError:
                continue
            if p.identifier == "node_tree":
                val = val.name if val else None
            lines.append(f"    prop {p.identifier}={_value(val)}")
        for i, s in enumerate(node.inputs):
            dv = _value(s.default_value) if hasattr(s, "default_value") else "-"
            lines.append(f"    in {i} {s.identifier} {s.bl_idname} {dv} linked={s.is_linked}")
    for link in sorted(tree.links, key=lambda l: (l.from_node.name, l.from_socket.identifier,
                                                  l.to_node.name, l.to_socket.identifier)):
        lines.append(f"  link {link.from_node.name}.{link.from_socket.identifier} -> "
                     f"{link.to_node.name}.{link.to_socket.identifier}")
    return lines


def describe_compositor(tree):
    """:func:`describe` and what it leaves out for a compositor tree: node positions, the
    images the nodes read (and which image feeds which input, whatever the nodes' names), the
    tree's custom properties and its drivers."""
    lines = describe(tree)
    for node in sorted(tree.nodes, key=lambda n: n.name):
        lines.append(f"  at {node.name} {_value(node.location)} width={_value(node.width)}")
        img = getattr(node, "image", None)
        if img is not None:
            lines.append(f"  image {node.name}: " + describe_image(img))
    feeds = [f"  feed {l.to_node.name}.{l.to_socket.name} <- {l.from_node.image.name}"
             f".{l.from_socket.name}" for l in tree.links
             if getattr(l.from_node, "image", None) is not None]
    lines += sorted(feeds)  # what feeds what, whatever the Image nodes are called
    for k in sorted(tree.keys()):
        v = tree[k]
        if k == "starbow_map":
            v = os.path.basename(v)
        lines.append(f"  custom {k}={_value(v)}")
    ad = tree.animation_data
    for fc in sorted(ad.drivers if ad else [], key=lambda f: (f.data_path, f.array_index)):
        d = fc.driver
        lines.append(f"  driver {fc.data_path}[{fc.array_index}] {d.type} {d.expression!r} "
                     f"simple={d.is_simple_expression} keys={len(fc.keyframe_points)} "
                     f"modifiers={len(fc.modifiers)}")
        for v in d.variables:
            for t in v.targets[:1]:
                lines.append(f"    var {v.name} {v.type} id={getattr(t.id, 'name', None)} "
                             f"id_type={t.id_type} path={t.data_path!r} "
                             f"transform={t.transform_type}/{t.transform_space}/"
                             f"{t.rotation_mode} fallback={t.use_fallback_value}:"
                             f"{_value(t.fallback_value)}")
    return lines


def describe_image(img):
    out = (f"{img.name} source={img.source} type={img.type} size={tuple(img.size)} "
           f"float={img.is_float} packed={img.packed_file is not None} "
           f"colorspace={img.colorspace_settings.name} "
           f"file={os.path.basename(img.filepath)!r} "
           f"custom={sorted((k, str(img[k])) for k in img.keys())}")
    if img.source == "GENERATED" or img.packed_file is not None:
        px = np.array(img.pixels[:], dtype=np.float32)
        out += f" pixels={hashlib.sha256(px.tobytes()).hexdigest()[:16]}"
    return out


def _map(temperatures, default, varying=False, frame=1, seed=0):
    from starbow.addon.core.radiance_map import RadianceMap

    rng = np.random.default_rng(seed)
    h = 8
    basis = [rng.random((h, 2 * h, 3), dtype=np.float32) for _ in temperatures]
    var = None
    combined = sum(basis)
    if varying:
        var = (rng.random((h, 2 * h, 3), dtype=np.float32),
               rng.random((h, 2 * h, 1), dtype=np.float32))
        combined = combined + var[0]
    return RadianceMap(temperatures=temperatures, basis=basis, combined=combined,
                       default_temperature=default, observer=(0.0, 0.0, 0.0), face_size=h // 2,
                       frame=frame, varying=var)


def compositors():
    """The set-up trees in several configurations, and a frame's lens compositor."""
    import starbow
    from starbow.addon.blender import cache, compat, compositor, frame
    try:
        from starbow.addon.blender import compositor_setup as setup
        from starbow.addon.blender import live
    except ImportError:  # a version before they moved to addon/blender (issue #22)
        from starbow.addon.ui import op_live as live
        from starbow.addon.ui import op_setup_compositor as setup

    starbow.register()
    out = []
    folder = tempfile.mkdtemp(prefix="starbow-snapshot-")
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    mine = bpy.data.node_groups.new("My Compositor", "CompositorNodeTree")
    compat.set_compositor_group(scene, mine)
    s = cam.starbow
    configs = [
        ("world spectral", dict(velocity_mode="WORLD", velocity=(0.1, 0.5, 0.0)),
         dict(), ((3500, 6504), 6504, False)),
        ("again", dict(), dict(), ((3500, 6504), 6504, False)),
        ("view, fallback to tint", dict(velocity_mode="VIEW", speed=0.7, effects="doppler",
                                        interpolation="Bicubic", exposure=-1.5),
         dict(sensor_fit="VERTICAL", shift_x=0.1, lens=35.0), ((3500, 5900, 10000), 5900, False)),
        ("motion, varying, tint", dict(velocity_mode="MOTION", rgb_model="tint"),
         dict(sensor_fit="HORIZONTAL"), ((6504,), 6504, True)),
        ("panorama", dict(velocity_mode="WORLD", rgb_model="spectral"),
         dict(type="PANO", panorama_type="EQUIRECTANGULAR"), ((3500, 6504), 6504, True)),
    ]
    before = set(bpy.data.node_groups.keys())
    for i, (label, settings, camera, (temps, default, varying)) in enumerate(configs):
        for k, v in settings.items():
            setattr(s, k, v)
        for k, v in camera.items():
            setattr(cam.data, k, v)
        rmap = _map(temps, default, varying, frame=i + 1, seed=i)
        rmap.info["cache"] = {"hit": False, "path": None, "key": f"{i:02d}" * 20}
        path = setup.map_file_for(scene, rmap)
        setup.write_map(rmap, path)
        warnings = []
        tree = setup.build_compositor(scene, cam, rmap, path, warnings)
        out.append(f"setup {label}: {os.path.basename(path)} warnings={warnings}")
        out.append(f"  scene compositor={getattr(compat.compositor_group(scene), 'name', None)} "
                   f"previous={getattr(scene.get(setup.PREVIOUS_KEY), 'name', None)} "
                   f"precision={scene.render.compositor_precision} "
                   f"saved precision={scene.get(setup.PRECISION_KEY)} "
                   f"compositing={scene.render.use_compositing} "
                   f"trees={[t.name for t in setup.compositor_trees(scene)]}")
        out += describe_compositor(tree)
        for name in sorted(set(bpy.data.node_groups.keys()) - before - {tree.name}):
            out += describe(bpy.data.node_groups[name])
        out.append(f"  images {sorted(i.name for i in bpy.data.images)}")
    previous = setup.remove_compositor(scene)
    out.append(f"removed: previous={getattr(previous, 'name', None)} "
               f"compositor={getattr(compat.compositor_group(scene), 'name', None)} "
               f"precision={scene.render.compositor_precision} keys={sorted(scene.keys())} "
               f"groups={sorted(set(bpy.data.node_groups.keys()) - before)} "
               f"images={sorted(i.name for i in bpy.data.images)}")

    # Camera Motion: the keys set-up makes.
    cam.location = (0.0, 0.0, 0.0)
    cam.keyframe_insert("location", frame=1)
    cam.location = (0.0, 10.0, 2.0)
    cam.keyframe_insert("location", frame=4)
    s.light_speed = 300.0
    betas = setup.bake_motion_velocity(scene, cam, [1, 2, 3, 4])
    out.append(f"motion betas {[_value(b) for b in betas]}")
    bag = setup._channelbag(cam)
    for i in range(3):
        fc = bag.fcurves.find("starbow.motion_velocity", index=i)
        out.append(f"  motion_velocity[{i}] " + " ".join(
            f"{_value(tuple(k.co))}:{k.interpolation}" for k in fc.keyframe_points))

    # A frame's lens compositor.
    for i, (temps, default, varying, model) in enumerate((
            ((3500, 6504), 6504, False, "spectral"), ((3500, 5900, 10000), 5900, False, "tint"),
            ((6504,), 6504, True, "spectral"), ((3500, 6504), 6504, True, "spectral"))):
        rmap = _map(temps, default, varying, seed=10 + i)
        lut = frame.build_lut(rmap.temperatures)
        rgb = frame.rgb_choice(model, rmap.temperatures, rmap.default_temperature)
        groups = set(bpy.data.node_groups.keys())
        comp = compositor.lens_compositor(scene, rmap, lut, rgb=rgb)
        out.append(f"frame compositor {i}: {temps} {model} varying={varying}")
        out += describe_compositor(comp.tree)
        for name in sorted(set(bpy.data.node_groups.keys()) - groups - {comp.tree.name}):
            out += describe(bpy.data.node_groups[name])
        comp.remove()
        out.append(f"  left {sorted(set(bpy.data.node_groups.keys()) - groups)} "
                   f"images {sorted(i.name for i in bpy.data.images)}")

    # The names of the map files.
    key = "0123456789abcdef" * 4
    out.append("names " + " ".join([
        os.path.basename(live.live_map_file(scene, 7, key)),
        cache._entry_name(7, key), cache._entry_name(None, key),
        os.path.basename(setup.map_file_for(scene, _map((6504,), 6504, frame=12)))[:23]]))
    for name in ("My Scene/2", "..", "Tunnel.001"):
        scene.name = name
        out.append(f"  {scene.name!r}: {os.path.basename(live.live_map_file(scene, 3, key))}")
    starbow.unregister()
    return out


def main():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out = []
    for i, cfg in enumerate(CONFIGS):
        lens.build_lens_group(name=f"Lens {i}", **cfg)
        doppler.build_doppler_group(name=f"Doppler {i}", **cfg)
    for tree in sorted(bpy.data.node_groups, key=lambda t: t.name):
        out += describe(tree)
    text = "\n".join(out) + "\n"
    sys.stdout.write(text)
    sys.stdout.write(f"sha256 {hashlib.sha256(text.encode()).hexdigest()}\n")
    if "--groups-only" not in sys.argv:
        text = "\n".join(compositors()) + "\n"
        sys.stdout.write(text)
        sys.stdout.write(f"sha256 {hashlib.sha256(text.encode()).hexdigest()}\n")


if __name__ == "__main__":
    main()
