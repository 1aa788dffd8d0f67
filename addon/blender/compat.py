# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender-version differences, in one place: Blender 5.0, 5.2 LTS and 5.3.

Everything else in Starbow calls these functions instead of testing versions.  They
feature-detect (``hasattr``) rather than compare ``bpy.app.version``.  What differs, as
measured with the PyPI ``bpy`` wheels 5.0.1 (Python 3.11), 5.2.4 and 5.3.1 (Python 3.13):

=============================  ======================  ======================================
                               5.0                     5.2 LTS / 5.3
=============================  ======================  ======================================
scene compositor               ``Scene.compositing_``  5.2: the same.  5.3: a stack
                               ``node_group``          ``Scene.compositor_effects``
                                                       (``SceneCompositorEffect``); the old
                                                       property still works on the *active*
                                                       effect but warns "expected to be
                                                       removed in Blender 6.0"
``render.compositor_device``   ``'CPU'`` by default    ``'GPU'`` by default (headless: EGL
                                                       through Mesa, with EGL_BAD_MATCH
                                                       lines on stderr)
``bpy.data.is_dirty`` (module  always True             always False (edits are not tracked)
/ background)
Image node on a multilayer     passes plus an          passes only
EXR                            ``Alpha`` output
OpenColorIO config             reference XYZ-E         reference ACES2065-1 (same XYZ → RGB
                               (OCIO 2.4)              processors, see ``core.colorspaces``)
``bpy.data.colorspace``        ``working_space``       5.3 adds ``ocio_config_path``
Cycles ``sampling_pattern``    ``TABULATED_SOBOL``     ``AUTOMATIC``
Geometry Nodes modifier        ID properties           ``modifier.properties.inputs``
inputs                         ``modifier[ident]``     ``.<ident>.value`` (typed RNA)
bundled Python                 ``lib/python3.11``      ``lib/python3.13``
=============================  ======================  ======================================

The same in all three (no function needed): layered actions and
``bpy_extras.anim_utils.action_get_channelbag_for_slot``, ``view_layer.lightgroups``,
``ImageFormatSettings.media_type`` (set before ``file_format``), OSL custom cameras
(``Camera.type = 'CUSTOM'``, ``cycles_custom``), the working-space names.

How the relativistic lens sits in 5.3's stack (measured): the effects run in order, each
effect's first Group Input socket receiving the previous effect's image (the first one's: the
render); an effect whose group never reads its input makes the render unnecessary and F12
skips it.  The lens builds its image from the baked map, so :func:`install_lens_effect` makes
it an effect of its own, **first** in the stack, ``enable_for_render`` (F12) and
``enable_for_preview`` (viewport compositor) on, active (shown in the editor), and switches
the other effects off for render and preview (recorded on the scene, switched back on by
:func:`uninstall_lens_effect`): the effects after it would otherwise be applied to the lens
image, or replace it if they read Render Layers themselves.  On 5.0 and 5.2 it is the scene's
one compositor group, as before.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys

import bpy

__all__ = [
    "LENS_EFFECT",
    "has_compositor_stack",
    "compositor_group",
    "set_compositor_group",
    "compositor_groups",
    "compositor_only",
    "install_lens_effect",
    "uninstall_lens_effect",
    "file_matches_disk",
    "blender_site_packages",
    "add_blender_site_packages",
    "ocio_config_path",
    "working_space",
    "image_pass_outputs",
]

#: Name of the compositor effect that holds Starbow's lens (Blender 5.3's stack).
LENS_EFFECT = "Starbow Lens"
#: Scene custom properties (5.3): the lens effect's name, and the other effects' (render,
#: preview) flags from before :func:`install_lens_effect` switched them off (JSON).
EFFECT_KEY = "starbow_lens_effect"
DISABLED_KEY = "starbow_disabled_effects"
DEFAULT_WORKING_SPACE = "Linear Rec.709"


# --------------------------------------------------------------------------------------------
# The scene's compositor
# --------------------------------------------------------------------------------------------

def has_compositor_stack() -> bool:
    """Whether scenes have a compositor-effect stack (Blender 5.3: ``scene.compositor_effects``).

    Returns
    -------
    bool
        False on 5.0 and 5.2, whose scenes have one ``compositing_node_group``.
    """
    return "compositor_effects" in bpy.types.Scene.bl_rna.properties


def compositor_group(scene):
    """The scene's compositor node group, without 5.3's deprecation warning.

    Parameters
    ----------
    scene : bpy.types.Scene

    Returns
    -------
    bpy.types.NodeTree or None
        5.0/5.2: ``scene.compositing_node_group``.  5.3: the node group of the active effect,
        which is what the deprecated property returns; when Starbow's lens effect is in the
        stack (:func:`install_lens_effect`), its group, whichever effect is active.
    """
    if not has_compositor_stack():
        return scene.compositing_node_group
    effects = scene.compositor_effects
    lens = _lens_effect(scene)
    if lens is not None:
        return lens.node_group
    return effects.active.node_group if effects.active is not None else None


def set_compositor_group(scene, tree) -> None:
    """Make ``tree`` the scene's compositor node group, without 5.3's deprecation warning.

    Parameters
    ----------
    scene : bpy.types.Scene
    tree : bpy.types.NodeTree or None
        A ``CompositorNodeTree``; None clears it.

    Notes
    -----
    5.0/5.2: sets ``scene.compositing_node_group``.  5.3: what the deprecated setter does,
    on Starbow's lens effect when there is one, else on the active effect; a new effect is made
    only when the stack is empty and ``tree`` is not None (the deprecated setter makes an empty
    one even for None).
    """
    if not has_compositor_stack():
        scene.compositing_node_group = tree
        return
    effects = scene.compositor_effects
    target = _lens_effect(scene) or effects.active
    if target is None:
        if tree is None:
            return
        target = effects.new(tree.name)
        effects.active = target
    target.node_group = tree


def compositor_groups(scene) -> list:
    """Every node group the scene's compositor holds, in evaluation order.

    Returns
    -------
    list of bpy.types.NodeTree
        5.0/5.2: ``[scene.compositing_node_group]`` or ``[]``.  5.3: the groups of all
        effects in the stack, enabled or not (effects without a group are left out).
    """
    if not has_compositor_stack():
        g = scene.compositing_node_group
        return [g] if g is not None else []
    return [e.node_group for e in scene.compositor_effects if e.node_group is not None]


@contextlib.contextmanager
def compositor_only(scene, tree):
    """Within the block, F12 on ``scene`` composites ``tree`` alone; everything comes back after.

    Parameters
    ----------
    scene : bpy.types.Scene
    tree : bpy.types.NodeTree
        The compositor group to render (e.g. a one-off lens tree for a command-line frame).

    Notes
    -----
    5.0/5.2: swaps ``scene.compositing_node_group``.  5.3: adds a temporary effect holding
    ``tree`` (for render and preview) and switches every other effect off for render; the
    temporary effect is removed and the flags and active effect restored afterwards, even
    when the block raises.
    """
    if not has_compositor_stack():
        saved = scene.compositing_node_group
        scene.compositing_node_group = tree
        try:
            yield
        finally:
            scene.compositing_node_group = saved
        return
    effects = scene.compositor_effects
    was_active = effects.active.name if effects.active is not None else None
    flags = [(e.name, e.enable_for_render) for e in effects]
    temp = effects.new("Starbow (temporary)")
    temp_name = temp.name
    try:
        temp.node_group = tree
        temp.enable_for_render = temp.enable_for_preview = True
        for e in effects:
            if e.name != temp_name:
                e.enable_for_render = False
        yield
    finally:
        temp = effects.get(temp_name)
        if temp is not None:
            effects.remove(temp)
        for name, render in flags:
            e = effects.get(name)
            if e is not None:
                e.enable_for_render = render
        if was_active is not None and effects.get(was_active) is not None:
            effects.active = effects[was_active]


def _lens_effect(scene):
    """Starbow's lens effect in a 5.3 stack, or None."""
    name = scene.get(EFFECT_KEY)
    if not isinstance(name, str):
        return None
    return scene.compositor_effects.get(name)


def _move_effect(scene, name, index) -> None:
    effects = scene.compositor_effects
    if [e.name for e in effects].index(name) == index:
        return  # the operator refuses a move to where it is ("Index is out of range")
    with bpy.context.temp_override(scene=scene):
        bpy.ops.scene.move_compositor_effect_to_index(name=name, index=index)


def install_lens_effect(scene, tree, name: str = LENS_EFFECT):
    """Put Starbow's lens group where F12 renders it and the viewport compositor shows it.

    Parameters
    ----------
    scene : bpy.types.Scene
    tree : bpy.types.NodeTree
        The lens compositor tree (it makes its image from the map and ignores the render).
    name : str
        5.3: the name of the effect that holds it.

    Returns
    -------
    bpy.types.NodeTree or None
        The group that was the scene's compositor (:func:`compositor_group`) before, unless
        it is ``tree``: the caller keeps it (an ID pointer keeps it alive) to give it back.
        On 5.3 it stays in its effect, only switched off, and :func:`uninstall_lens_effect`
        switches it back on.

    Notes
    -----
    5.3: an effect of its own (reused when Starbow's effect is already there), first in the
    stack, enabled for render and preview, active; every other effect switched off for render
    and preview, its previous flags recorded on the scene.  Calling it again (a new bake)
    re-points the same effect.
    """
    if not has_compositor_stack():
        previous = scene.compositing_node_group
        scene.compositing_node_group = tree
        return previous if previous != tree else None
    previous = compositor_group(scene)
    effects = scene.compositor_effects
    lens = _lens_effect(scene)
    if lens is None:
        lens = effects.new(name)
        scene[EFFECT_KEY] = lens.name
    lens.node_group = tree
    lens.enable_for_render = lens.enable_for_preview = True
    _move_effect(scene, lens.name, 0)
    effects.active = lens
    disabled = json.loads(scene.get(DISABLED_KEY, "{}"))
    for e in effects:
        if e.name == lens.name or e.name in disabled:
            continue
        if e.enable_for_render or e.enable_for_preview:
            disabled[e.name] = [bool(e.enable_for_render), bool(e.enable_for_preview)]
            e.enable_for_render = e.enable_for_preview = False
    scene[DISABLED_KEY] = json.dumps(disabled, sort_keys=True)
    return previous if previous != tree else None


def uninstall_lens_effect(scene, previous=None, lens=None) -> None:
    """Undo :func:`install_lens_effect`: the scene's compositor is the artist's again.

    Parameters
    ----------
    scene : bpy.types.Scene
    previous : bpy.types.NodeTree or None
        5.0/5.2: the group :func:`install_lens_effect` returned; it becomes the scene's
        compositor again when the scene has none (the lens tree was removed first) or it is
        still ``lens``.  Unused on 5.3.
    lens : bpy.types.NodeTree or None
        5.0/5.2: the lens tree, when it has not been removed.  Unused on 5.3.

    Notes
    -----
    5.3: removes Starbow's effect and switches the recorded effects back on with their old
    flags (those the artist deleted meanwhile are skipped); the first remaining effect becomes
    active.  Safe to call when nothing was installed.
    """
    if not has_compositor_stack():
        current = scene.compositing_node_group
        if current is None or (lens is not None and current == lens):
            scene.compositing_node_group = previous
        return
    effects = scene.compositor_effects
    effect = _lens_effect(scene)
    if effect is not None:
        effects.remove(effect)
    try:
        disabled = json.loads(scene.get(DISABLED_KEY, "{}"))
    except (TypeError, ValueError):
        disabled = {}
    for name, (render, preview) in disabled.items():
        e = effects.get(name)
        if e is not None:
            e.enable_for_render, e.enable_for_preview = bool(render), bool(preview)
    for key in (EFFECT_KEY, DISABLED_KEY):
        if key in scene:
            del scene[key]
    if effects.active is None and len(effects):
        effects.active = effects[0]


# --------------------------------------------------------------------------------------------
# Files, paths, colour
# --------------------------------------------------------------------------------------------

def file_matches_disk() -> bool:
    """Whether Blender can vouch that the open file is exactly its saved .blend.

    Returns
    -------
    bool
        True only with a saved file, in an interactive Blender, with ``is_dirty`` False.
        In background mode and in the ``bpy`` module ``is_dirty`` means nothing (measured:
        always True in 5.0, always False in 5.2 and 5.3, whatever Python changes), so this is
        False there.
    """
    return bool(bpy.data.filepath and bpy.data.is_saved and not bpy.app.background
                and not bpy.data.is_dirty)


def blender_site_packages() -> str | None:
    """Blender's own ``site-packages`` (OpenImageIO, PyOpenColorIO, Cycles' ``oslquery``).

    Returns
    -------
    str or None
        ``<system PYTHON resource>/lib/python3.X/site-packages`` for the running Python
        (3.11 for 5.0, 3.13 for 5.2/5.3), else the only ``python3*`` folder there; None if
        there is none.
    """
    root = os.path.join(bpy.utils.system_resource("PYTHON"), "lib")
    exact = os.path.join(root, f"python{sys.version_info[0]}.{sys.version_info[1]}",
                         "site-packages")
    if os.path.isdir(exact):
        return exact
    try:
        found = sorted(d for d in os.listdir(root) if d.startswith("python3"))
    except OSError:
        return None
    for d in reversed(found):
        p = os.path.join(root, d, "site-packages")
        if os.path.isdir(p):
            return p
    return None


def add_blender_site_packages() -> str | None:
    """Append :func:`blender_site_packages` to ``sys.path`` (once); return it (or None)."""
    path = blender_site_packages()
    if path is not None and path not in sys.path:
        sys.path.append(path)
    return path


def ocio_config_path() -> str | None:
    """The OpenColorIO config the running Blender uses.

    Returns
    -------
    str or None
        ``bpy.data.colorspace.ocio_config_path`` where Blender reports it (5.3), else
        ``$OCIO`` when set, else the bundled ``datafiles/colormanagement/config.ocio``; None
        when none of them is a file.
    """
    cs = getattr(bpy.data, "colorspace", None)
    for p in (getattr(cs, "ocio_config_path", None), os.environ.get("OCIO")):
        if p and os.path.isfile(p):
            return p
    folder = bpy.utils.system_resource("DATAFILES", path="colormanagement")
    p = os.path.join(folder, "config.ocio") if folder else ""
    return p if os.path.isfile(p) else None


def working_space() -> str:
    """The open file's scene-linear working space name (``bpy.data.colorspace.working_space``).

    Returns
    -------
    str
        ``'Linear Rec.709'``, ``'Linear Rec.2020'`` or ``'ACEScg'`` in 5.0-5.3;
        ``'Linear Rec.709'`` where Blender has no such setting.
    """
    cs = getattr(bpy.data, "colorspace", None)
    return getattr(cs, "working_space", DEFAULT_WORKING_SPACE) if cs is not None \
        else DEFAULT_WORKING_SPACE


def image_pass_outputs(node) -> list:
    """The pass outputs of a compositor Image node on a multilayer EXR, in file order.

    Parameters
    ----------
    node : bpy.types.CompositorNodeImage

    Returns
    -------
    list of str
        Output names without the ``Alpha`` output that 5.0 adds after ``Combined``
        (5.2 and 5.3 have none) and without unavailable sockets.
    """
    return [o.name for o in node.outputs
            if o.enabled and not (o.name == "Alpha" and o.bl_idname == "NodeSocketFloat")]


def set_modifier_input(modifier, name, value) -> None:
    """Set the input ``name`` (the node group's socket name) of a Geometry Nodes modifier.

    5.0 keeps the values as ID properties of the modifier, keyed by the socket's identifier
    (``modifier["Socket_2"] = value``); 5.2 and 5.3 have typed RNA,
    ``modifier.properties.inputs.Socket_2.value`` (the ID-property access is gone).

    Raises
    ------
    KeyError
        The modifier's group has no input of that name.
    """
    items = modifier.node_group.interface.items_tree
    ident = next((it.identifier for it in items if it.item_type == "SOCKET"
                  and it.in_out == "INPUT" and it.name == name), None)
    if ident is None:
        raise KeyError(f"the group {modifier.node_group.name!r} has no input {name!r}")
    props = getattr(modifier, "properties", None)
    if props is not None and hasattr(props, "inputs"):
        getattr(props.inputs, ident).value = value
    else:
        modifier[ident] = value
