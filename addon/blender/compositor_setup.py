# SPDX-License-Identifier: GPL-3.0-or-later
"""Set Up Relativistic Compositor and its undo, in Blender's data: what the operators
``starbow.setup_compositor`` and ``starbow.remove_compositor`` (:mod:`..ui.op_setup_compositor`)
and the live preview (:mod:`.live`) call.

Set-up bakes (or reuses) the radiance map of the current frame and makes the scene's compositor
the relativistic lens: a node tree "Starbow Compositor" (the scene's compositor group; in
Blender 5.3 an effect "Starbow Lens" of its own, first in the stack, the others switched off
until removal: ``compat.install_lens_effect``) with

* an Image node on the map file (multilayer EXR, layer ``Starbow``, one output per basis
  ``T<kelvin>``), a copy of the cached map kept next to the .blend
  (``//starbow_cache/<blend>/compositor_<scene>_<frame>_<key>.exr``; the newest few and those
  in use are kept);
* the Doppler–searchlight LUT image, packed into the .blend;
* a blank canvas image of the render resolution (its size is the output's);
* the lens group node, its inputs **driven** by the camera, with simple expressions only (no
  Python, so they run without "Auto Run Python Scripts"):

  ``Beta``
      World Vector: the camera's ``starbow.velocity``; Along View: ``starbow.speed`` times the
      view direction −(third column of Rz·Ry·Rx) from the camera's world rotation; Camera
      Motion: ``starbow.motion_velocity``, which set-up keyframes on every frame of the scene
      range with the β of the camera's animated motion.  Each limited to
      ``|β| ≤ BETA_LIMIT`` like the renderer.
  ``Rotation``
      The camera's world rotation, Euler XYZ (``TRANSFORMS`` ``ROT_X/Y/Z``, world space).
  ``Exposure``
      The camera's ``starbow.exposure``.
  ``Scale X/Y``, ``Offset X/Y`` (perspective)
      The camera's focal length, sensor and lens shift (so zooms follow).

Menus cannot be driven: Effects, Interpolation and Projection are copied from the camera when
set-up runs.  The compositor precision is set to Full (the viewport compositor would otherwise
work in half floats, which the searchlight effect overflows at high speed).  F12 then renders
the composite without rendering the scene (the tree has no Render Layers node), and the
viewport compositor shows it live, but always from the position of the baked frame.  The scene's previous compositor node group is kept (a custom property
``starbow_previous_compositor`` on the scene points at it) and comes back with
:func:`remove_compositor`.
"""

from __future__ import annotations

import os
import shutil
import uuid
from dataclasses import dataclass

import bpy
from bpy_extras import anim_utils

from ...node_groups import lens
from ..core import velocity as vel
from ..core.errors import StarbowError
from ..core.files import atomic_write, map_file_name, map_file_prefix
from . import cache, camera_bridge, compat
from .compositor import KeptLens, follow_rgb_model, free_name, lens_compositor
from .frame import build_lut, rgb_choice
from .pipeline import bake_current_frame, describe_map
from .progress import Progress

TREE_NAME = "Starbow Compositor"
LENS_GROUP = "Starbow Compositor Lens"
LENS_NODE = "Starbow Lens"
#: Custom properties: on the scene, the compositor group set-up replaced; on every data-block
#: set-up made, the name of its scene.
PREVIOUS_KEY = "starbow_previous_compositor"
PRECISION_KEY = "starbow_previous_compositor_precision"
TAG = "starbow_compositor"  # on the tree
PART_TAG = "starbow_compositor_part"  # on its images and lens group

#: Drivers read the camera's settings with this value when they cannot (the extension is not
#: enabled): β = 0 and exposure 0, i.e. the baked map seen at rest.
FALLBACK = 0.0


# --------------------------------------------------------------------------------------------
# Finding and removing what set-up made
# --------------------------------------------------------------------------------------------

def compositor_trees(scene):
    """The node trees set-up made for ``scene`` (the active one first)."""
    out = []
    cur = compat.compositor_group(scene)
    if cur is not None and TAG in cur:
        out.append(cur)
    out += [t for t in bpy.data.node_groups
            if t not in out and t.get(TAG) == scene.name]
    return out


def _owned(tree):
    """The data-blocks a set-up tree owns: its tagged images and its lens group."""
    owned = []
    for node in tree.nodes:
        idb = getattr(node, "image", None) or getattr(node, "node_tree", None)
        if idb is not None and PART_TAG in idb and idb not in owned:
            owned.append(idb)
    return owned


def _remove_tree(tree):
    owned = _owned(tree)
    bpy.data.node_groups.remove(tree)
    for idb in owned:
        if isinstance(idb, bpy.types.Image):
            bpy.data.images.remove(idb)
        elif idb.users == 0:
            bpy.data.node_groups.remove(idb)


def remove_compositor(scene):
    """Remove set-up's trees and give ``scene`` its previous compositor back.

    Returns the restored node group (or None).
    """
    previous = scene.get(PREVIOUS_KEY)
    for tree in compositor_trees(scene):
        _remove_tree(tree)
    if PREVIOUS_KEY in scene:
        del scene[PREVIOUS_KEY]
    if not isinstance(previous, bpy.types.NodeTree):
        previous = None
    compat.uninstall_lens_effect(scene, previous)
    if PRECISION_KEY in scene:
        try:
            scene.render.compositor_precision = scene[PRECISION_KEY]
        except (TypeError, ValueError):
            pass
        del scene[PRECISION_KEY]
    return previous


# --------------------------------------------------------------------------------------------
# Camera Motion: β per frame as keyframes
# --------------------------------------------------------------------------------------------

def _channelbag(obj):

    ad = obj.animation_data
    if ad is None or ad.action is None or ad.action_slot is None:
        return None
    return anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)


def bake_motion_velocity(scene, cam, frames):
    """Keyframe ``cam.starbow.motion_velocity`` on ``frames`` (linear in between) with the β
    :func:`.props.evaluate_velocity` gives there: the camera's world velocity from its
    positions half a frame either side, over ``light_speed``, limited to ``|β| ≤ BETA_LIMIT``.

    Earlier keys of ``motion_velocity`` are replaced.  Returns the list of β.
    """
    s = cam.starbow
    frames = list(frames)
    fps = scene.render.fps / scene.render.fps_base
    keep = (scene.frame_current, scene.frame_subframe)
    try:
        pos = {}
        for f in [frames[0] - 1] + frames:  # positions at f + 1/2
            scene.frame_set(f, subframe=0.5)
            pos[f] = cam.matrix_world.translation.copy()
        betas = []
        for f in frames:
            prev = pos.get(f - 1)
            if prev is None:  # a gap in the frames: position half a frame before
                scene.frame_set(f - 1, subframe=0.5)
                prev = cam.matrix_world.translation.copy()
            v = vel.evaluate("MOTION", camera_velocity=tuple((pos[f] - prev) * fps),
                             light_speed=s.light_speed)
            betas.append(v.beta)
    finally:
        scene.frame_set(keep[0], subframe=keep[1])
    bag = _channelbag(cam)
    if bag is not None:
        for i in range(3):
            fc = bag.fcurves.find("starbow.motion_velocity", index=i)
            if fc is not None:
                bag.fcurves.remove(fc)
    s.motion_velocity = betas[0]
    if not cam.keyframe_insert("starbow.motion_velocity", frame=frames[0]):
        raise StarbowError(f"cannot keyframe the camera {cam.name!r} (linked or locked?)")
    bag = _channelbag(cam)
    for i in range(3):
        fc = bag.fcurves.find("starbow.motion_velocity", index=i)
        kp = fc.keyframe_points
        kp.clear()
        kp.add(len(frames))
        kp.foreach_set("co", [x for f, b in zip(frames, betas) for x in (f, b[i])])
        for k in kp:
            k.interpolation = "LINEAR"
        fc.update()
    return betas


# --------------------------------------------------------------------------------------------
# Drivers
# --------------------------------------------------------------------------------------------

def _prop_var(driver, name, id_type, idb, path):
    v = driver.variables.new()
    v.name = name
    v.type = "SINGLE_PROP"
    t = v.targets[0]
    t.id_type = id_type
    t.id = idb
    t.data_path = path
    t.use_fallback_value = True
    t.fallback_value = FALLBACK
    return v


def _rot_var(driver, name, obj, axis):
    v = driver.variables.new()
    v.name = name
    v.type = "TRANSFORMS"
    t = v.targets[0]
    t.id = obj
    t.transform_type = f"ROT_{axis}"
    t.transform_space = "WORLD_SPACE"
    t.rotation_mode = "XYZ"
    return v


def _drive(socket, index, expression, variables):
    """A simple-expression driver on ``socket.default_value[index]`` (``index=None``: a
    scalar); ``variables``: callables ``(driver) -> variable``."""
    fc = socket.driver_add("default_value") if index is None else \
        socket.driver_add("default_value", index)
    # Blender 5.0 gives a new driver F-curve two keys (0, 0) and (1, 1): an identity mapping
    # that is off by float rounding between them.  Without keys or modifiers the F-curve passes
    # the driver's value on exactly.
    fc.keyframe_points.clear()
    for m in list(fc.modifiers):
        fc.modifiers.remove(m)
    d = fc.driver
    d.type = "SCRIPTED"
    for v in list(d.variables):
        d.variables.remove(v)
    for make in variables:
        make(d)
    d.expression = expression
    if not d.is_simple_expression:  # pragma: no cover - a programming error
        raise StarbowError(f"internal: driver expression {expression!r} is not simple")
    return fc


def _num(x):
    return repr(float(x))


#: The third column of Rz·Ry·Rx (the camera's +Z; the view is its negative) from world Euler
#: XYZ angles rx, ry, rz.
CAMERA_Z_EXPRESSIONS = (
    "cos(rz)*sin(ry)*cos(rx) + sin(rz)*sin(rx)",
    "sin(rz)*sin(ry)*cos(rx) - cos(rz)*sin(rx)",
    "cos(ry)*cos(rx)",
)


def beta_expressions(mode):
    """The three driver expressions of ``Beta`` in a velocity mode (see the module docstring).

    ``VIEW``: variables ``s`` (speed), ``rx``, ``ry``, ``rz``; else ``x``, ``y``, ``z``.
    """
    if mode == "VIEW":
        return tuple(f"-s*({e})" for e in CAMERA_Z_EXPRESSIONS)
    lim = _num(vel.BETA_LIMIT)
    return tuple(f"{c}*min(1.0, {lim}/sqrt(x*x + y*y + z*z + 1e-30))" for c in "xyz")


def add_drivers(node, cam, mode, model, scene):
    """Drive the lens node's Beta, Rotation, Exposure and (perspective) image-plane inputs."""
    rot = [lambda d, a=a: _rot_var(d, f"r{a.lower()}", cam, a) for a in "XYZ"]
    if mode == "VIEW":
        speed = [lambda d: _prop_var(d, "s", "OBJECT", cam, "starbow.speed")]
        for i, e in enumerate(beta_expressions("VIEW")):
            _drive(node.inputs["Beta"], i, e, speed + rot)
    else:
        path = "starbow.motion_velocity" if mode == "MOTION" else "starbow.velocity"
        comps = [lambda d, i=i, n=n: _prop_var(d, n, "OBJECT", cam, f"{path}[{i}]")
                 for i, n in enumerate("xyz")]
        for i, e in enumerate(beta_expressions(mode)):
            _drive(node.inputs["Beta"], i, e, comps)
    for i, a in enumerate("XYZ"):
        _drive(node.inputs["Rotation"], i, f"r{a.lower()}", [rot[i]])
    _drive(node.inputs["Exposure"], None, "e",
           [lambda d: _prop_var(d, "e", "OBJECT", cam, "starbow.exposure")])
    if model.projection != "PERSP":
        return
    # CameraModel.plane_params with the camera's lens, sensor and shift as variables; the
    # resolution and the sensor fit are fixed at set-up.
    w, h = float(model.width), float(model.height)
    a = model.pixel_aspect_y / model.pixel_aspect_x
    fit = model.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if w >= h * a else "VERTICAL"
        sensor = "sensor_width"
    else:
        sensor = "sensor_width" if fit == "HORIZONTAL" else "sensor_height"
    f_dim = w if fit == "HORIZONTAL" else h * a
    data = cam.data
    lens_vars = [lambda d: _prop_var(d, "lens", "CAMERA", data, "lens"),
                 lambda d: _prop_var(d, "sensor", "CAMERA", data, sensor)]
    s = f"sensor/({_num(f_dim)}*lens)"
    _drive(node.inputs["Scale X"], None, s, lens_vars)
    _drive(node.inputs["Scale Y"], None, f"{s}*{_num(a)}", lens_vars)
    _drive(node.inputs["Offset X"], None, f"({_num(-w / 2)} + shift_x*{_num(f_dim)})*{s}",
           lens_vars + [lambda d: _prop_var(d, "shift_x", "CAMERA", data, "shift_x")])
    _drive(node.inputs["Offset Y"], None, f"({_num(-h / 2 * a)} + shift_y*{_num(f_dim)})*{s}",
           lens_vars + [lambda d: _prop_var(d, "shift_y", "CAMERA", data, "shift_y")])


# --------------------------------------------------------------------------------------------
# Building the tree
# --------------------------------------------------------------------------------------------

#: Map files set-up keeps per scene besides those an image of the open file reads, so that
#: undoing a set-up or two finds its map again.
MAPS_KEPT = 4


def map_file_for(scene, rmap):
    """Where set-up keeps the map its compositor reads: next to the .blend when it is saved
    (``//starbow_cache/<blend>/compositor_<scene>_<frame>_<key>.exr``), named by content."""
    key = (rmap.info.get("cache") or {}).get("key") or uuid.uuid4().hex
    return os.path.join(cache.cache_dir_for(scene),
                        map_file_name("compositor", rmap.frame, key, scene_name=scene.name))


def write_map(rmap, path):
    """Copy the (cached) map to ``path`` atomically: the capture cache prunes its own files."""
    if os.path.isfile(path):
        os.utime(path)
        return
    os.makedirs(os.path.dirname(path), exist_ok=True)
    src = (rmap.info.get("cache") or {}).get("path")
    if src and os.path.isfile(src):
        atomic_write(path, lambda tmp: shutil.copyfile(src, tmp))
    else:
        rmap.save(path)  # atomic itself


def prune_maps(scene, keep=MAPS_KEPT):
    """Delete the scene's older set-up map files: any file an image of the open .blend reads
    and the newest ``keep`` others stay."""
    folder = cache.cache_dir_for(scene)
    in_use = {os.path.normcase(os.path.abspath(bpy.path.abspath(img.filepath)))
              for img in bpy.data.images if img.filepath}
    try:
        names = [n for n in os.listdir(folder)
                 if n.startswith(map_file_prefix("compositor", scene.name))
                 and n.endswith(".exr")]
    except OSError:
        return
    entries = []
    for n in names:
        p = os.path.join(folder, n)
        if os.path.normcase(os.path.abspath(p)) in in_use:
            continue
        try:
            entries.append((os.path.getmtime(p), p))
        except OSError:
            pass
    entries.sort(reverse=True)
    for _, p in entries[keep:]:
        try:
            os.remove(p)
        except OSError:
            pass



def build_compositor(scene, cam, rmap, map_path, warnings=None):
    """Make the "Starbow Compositor" tree of ``scene`` from a baked map; returns the tree.

    The tree is the shared lens compositor's (:func:`.compositor.lens_compositor`)
    with the map read from its file, a packed LUT (and, for the spectral RGB model, its packed
    table) and drivers from the camera.  The previous set-up of ``scene`` (if any) is replaced;
    the group it replaced stays the one :func:`remove_compositor` restores.  Why the spectral
    RGB model fell back to tint, if it did, is appended to ``warnings``; the model the tree
    shows is its ``starbow_rgb_model`` (the camera's setting when it was built).
    """
    model = camera_bridge.camera_model(scene, cam)
    s = cam.starbow
    lut = build_lut(rmap.temperatures, rmap.log_doppler)
    rgb = rgb_choice(s.rgb_model, rmap.temperatures, rmap.default_temperature)
    if rgb.warning and warnings is not None:
        warnings.append(rgb.warning)
    values = lens.lens_inputs(model, (0.0, 0.0, 0.0), lut, s.effects, s.exposure,
                              interpolation=s.interpolation, rgb_table=rgb.table,
                              rgb_model=rgb.model)

    # Fresh names: build_lens_group rebuilds a group of the same name in place, and the old
    # set-up must stay intact until the new one is complete.
    comp = lens_compositor(scene, rmap, lut, name=free_name(bpy.data.node_groups, TREE_NAME),
                           rgb=rgb, kept=KeptLens(
                               map_path=map_path, scene_name=scene.name, node_name=LENS_NODE,
                               group_name=free_name(bpy.data.node_groups, LENS_GROUP)))
    try:
        tree, group = comp.tree, comp.group
        tree[TAG] = scene.name
        group[PART_TAG] = scene.name
        for node in tree.nodes:  # the map, canvas, LUT and table images
            if getattr(node, "image", None) is not None:
                node.image[PART_TAG] = scene.name
        lens.set_lens_inputs(comp.node, follow_rgb_model(comp.node, values))
        add_drivers(comp.node, cam, s.velocity_mode, model, scene)
    except Exception:
        comp.remove()
        raise
    comp.keep()
    tree["starbow_frame"] = int(rmap.frame)
    tree["starbow_camera"] = cam.name
    tree["starbow_velocity_mode"] = s.velocity_mode
    tree["starbow_map"] = map_path
    tree["starbow_rgb_model"] = s.rgb_model

    old_trees = compositor_trees(scene)
    displaced = compat.install_lens_effect(scene, tree)
    if displaced is not None and TAG not in displaced:
        scene[PREVIOUS_KEY] = displaced  # an ID pointer: it keeps the group alive when saved
    elif displaced is None and not old_trees and PREVIOUS_KEY in scene:
        del scene[PREVIOUS_KEY]  # stale
    scene.render.use_compositing = True
    # The viewport compositor works in half floats unless told otherwise; the searchlight
    # effect (up to D⁻⁴) overflows them at high speeds.
    if scene.render.compositor_precision != "FULL":
        scene[PRECISION_KEY] = scene.render.compositor_precision
        scene.render.compositor_precision = "FULL"
    for old in old_trees:
        if old != tree:
            _remove_tree(old)
    for idb, base in ((tree, TREE_NAME), (group, LENS_GROUP)):
        if idb.name != base and base not in bpy.data.node_groups:
            idb.name = base
    return tree


# --------------------------------------------------------------------------------------------
# The set-up, as the operator runs it
# --------------------------------------------------------------------------------------------

@dataclass
class SetUp:
    """What :func:`setup_compositor` made: the tree, the map it reads and where, and why the
    spectral RGB model fell back to tint (if it did)."""

    tree: object
    rmap: object
    path: str
    rgb_warnings: list


def setup_compositor(context):
    """Set Up Relativistic Compositor on ``context.scene``: bake (or reuse) the current frame's
    map, keep a copy next to the .blend, in Camera Motion mode key ``motion_velocity`` on the
    scene range, and build the tree (:func:`build_compositor`); older map files are pruned.

    Raises
    ------
    StarbowError
        No camera, a camera or engine Starbow cannot use, a failed bake.
    """
    scene = context.scene
    cam = camera_bridge.camera_object(scene)
    camera_bridge.camera_model(scene, cam)  # unsupported cameras fail before the bake
    if getattr(cam, "starbow", None) is None:
        raise StarbowError("the Starbow add-on's camera settings are not registered")
    mode = cam.starbow.velocity_mode
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    progress = Progress(context, 2 if mode == "MOTION" else 1)
    try:
        rmap = bake_current_frame(scene, progress)
        progress.step_done(describe_map(rmap))
        path = map_file_for(scene, rmap)
        write_map(rmap, path)
        if mode == "MOTION":
            bake_motion_velocity(scene, cam, frames)
            progress.step_done(f"keyed the camera's motion β on frames "
                               f"{frames[0]}-{frames[-1]}")
        rgb_warnings = []
        tree = build_compositor(scene, cam, rmap, path, rgb_warnings)
        prune_maps(scene)
    finally:
        progress.end()
    cam.update_tag()  # the drivers read the camera's evaluated copy
    scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)
    return SetUp(tree, rmap, path, rgb_warnings)
