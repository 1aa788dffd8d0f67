# SPDX-License-Identifier: GPL-3.0-or-later
"""The one compositor builder: a node tree that runs a Starbow group on images, and its output.

Every Starbow image goes through a compositor tree whose one group node is the *Starbow Lens*
(radiance map → the moving observer's view) or *Starbow Doppler* (the direct method's rendered
channels → their Doppler and searchlight): the command line's frames and the direct method
build one per frame and remove it again (:meth:`Compositor.remove`: a frame leaves no trace in
the file), the *Set Up Relativistic Compositor* operator builds one that stays, driven by the
camera.  :func:`write_composite` renders a tree into a file, atomically, with every scene
setting it touches restored.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ..core import exr, vartemp
from ..core.errors import StarbowError
from ..core.files import atomic_write
from ..core.radiance_map import LAYER
from ...node_groups import images as node_images
from ...node_groups import lens
from ...node_groups.panels import moving_part_socket
from ...node_groups.terms import MOVING_RGB_MENU
from ...node_groups.toolkit import set_inputs
from . import camera_bridge, compat
from .quiet import quiet_blender
from .scene_state import Changes, set_image_format

__all__ = ["Compositor", "KeptLens", "lens_compositor", "rgb_basis", "feed_rgb_table",
           "feed_varying", "feed_planck_table", "feed_log_doppler", "feed_moving_parts",
           "follow_rgb_model",
           "write_composite"]


class Compositor:
    """A compositor tree running one node group on images.

    Parameters
    ----------
    name : str
        The tree's name (Blender makes it unique).
    group : callable
        ``group() -> bpy.types.NodeTree``: builds the group the tree runs.  It is called here,
        so every node group it creates (with its sub-groups) is one this compositor made.

    :meth:`feed` connects an image to one of the group's inputs, :meth:`show` chooses which of
    its outputs the tree outputs, :meth:`write` renders the tree into a file.  Every image and
    node group made for it (:meth:`own`) is removed by :meth:`remove`; :meth:`keep` hands them
    to the file instead.
    """

    def __init__(self, name, group, *, node_name=None):
        self._groups_before = set(bpy.data.node_groups.keys())
        self._images = []
        self.tree = None
        self.inputs_finite = True  # every array fed is finite (see write_composite)
        try:
            self.group = group()
            tree = self.tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
            tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
            node = self.node = tree.nodes.new("CompositorNodeGroup")
            node.node_tree = self.group
            if node_name:
                node.name = node.label = node_name
            node.location = (0, 0)
            node.width = 240
            self.out = tree.nodes.new("NodeGroupOutput")
            self.out.location = (320, 0)
            self._row = 200
            self.show("Image")
        except BaseException:
            self.remove()
            raise

    def own(self, image):
        """Record ``image`` as made for this compositor; returns it."""
        self._images.append(image)
        return image

    def feed(self, socket, image, output=0, *, label=None, layer=None):
        """Connect ``image`` (its output ``output``: index or pass name) to the group's input
        ``socket``; returns the Image node."""
        src = self.tree.nodes.new("CompositorNodeImage")
        src.image = image
        if layer is not None:
            src.layer = layer
        if label:
            src.name = src.label = label
        src.location = (-360, self._row)
        self._row -= 200
        out = src.outputs.get(output) if isinstance(output, str) else src.outputs[output]
        if out is None:
            raise StarbowError(f"the image {image.filepath or image.name} has no pass "
                               f"{output!r}")
        self.tree.links.new(out, self.node.inputs[socket])
        return src

    def feed_array(self, socket, name, array):
        """Feed a float image made from ``array`` (``(H, W, C)``, top row first)."""
        self.inputs_finite = self.inputs_finite and bool(np.isfinite(array).all())
        return self.feed(socket, self.own(node_images.new_float_image(name, array)))

    def show(self, socket):
        """Output the group's output ``socket`` (e.g. ``'Image'``, ``'Doppler Factor'``)."""
        self.tree.links.new(self.node.outputs[socket], self.out.inputs[0])

    def write(self, scene, output, overlay_text=None):
        """Render the tree as ``scene``'s compositor into ``output`` (see :func:`write_composite`)."""
        return write_composite(scene, self.tree, output, overlay_text,
                               finite_inputs=self.inputs_finite)

    def render(self, scene, values, output, overlay_text=None, socket="Image"):
        """Set the group's inputs to ``values``, output its ``socket`` and write ``output``.

        Returns
        -------
        dict
            :func:`write_composite`'s timings.
        """
        set_inputs(self.node, follow_rgb_model(self.node, values))
        self.show(socket)
        return self.write(scene, output, overlay_text)

    def keep(self):
        """Leave the tree, its groups and images in the file (nothing to remove any more)."""
        self._images = []
        self._groups_before = None

    def remove(self):
        """Delete the tree, the node groups made with it and its images."""
        for img in self._images:
            try:
                bpy.data.images.remove(img)
            except ReferenceError:
                pass
        self._images = []
        if self._groups_before is None:
            return
        for name in set(bpy.data.node_groups.keys()) - self._groups_before:
            group = bpy.data.node_groups.get(name)
            if group is not None:
                bpy.data.node_groups.remove(group)
        self._groups_before = None


def feed_planck_table(comp, name, *, pack=False, label=None):
    """Feed the Planck table of the file's working space (:mod:`..core.vartemp`) to the
    *Varying Temperature* panel's ``Planck Table`` input and set its range; returns the image."""
    table = vartemp.build_planck_table(compat.working_space())
    # to_image_rows() is in Blender's row order (bottom first); new_float_image takes top first.
    img = comp.own(node_images.new_float_image(name, table.to_image_rows()[::-1], pack=pack))
    comp.feed("Planck Table", img, label=label)
    set_inputs(comp.node, {"Planck log T min": table.log_t_min,
                           "Planck log T max": table.log_t_max})
    return img


def feed_varying(comp, varying, prefix):
    """Feed the *Varying Temperature* panel: ``varying = (colour, Y·lnT)`` images and the
    Planck table (:func:`feed_planck_table`), named ``<prefix> Varying`` and so on."""
    colour, weighted = varying
    comp.feed_array("Varying", f"{prefix} Varying", colour)
    comp.feed_array("Varying Log T", f"{prefix} Varying Log T",
                    np.repeat(np.asarray(weighted)[..., :1], 3, axis=-1))
    feed_planck_table(comp, f"{prefix} Planck Table")


def feed_log_doppler(comp, log_doppler, prefix):
    """Feed the *Moving Objects* panel: the ``(H, W, 2)`` (ln D_e·coverage, coverage) of
    moving objects (:mod:`.moving`), as the image ``<prefix> Motion Log D`` (R, G; B = 0)."""
    ld = np.asarray(log_doppler, dtype=np.float32)
    comp.feed_array("Motion Log D", f"{prefix} Motion Log D",
                    np.concatenate([ld[..., :2], np.zeros_like(ld[..., :1])], axis=-1))


def follow_rgb_model(node, values):
    """``values`` with the moving part's *Moving RGB Model* set as *RGB Model* where the
    group ``node`` has one (:data:`...node_groups.terms.MOVING_RGB_MENU`)."""
    if "RGB Model" in values and MOVING_RGB_MENU in node.inputs:
        return {**values, MOVING_RGB_MENU: values["RGB Model"]}
    return values


def feed_moving_parts(comp, temperatures, names, parts, prefix):
    """Feed each basis's moving part (``parts``: ``{temperature: (H, W, 3)}``) to its
    ``"<basis name> Moving"`` input, as the image ``<prefix> <basis name> Moving``."""
    for t, m in parts.items():
        socket = moving_part_socket(names[list(temperatures).index(t)])
        comp.feed_array(socket, f"{prefix} {socket}", m)


@dataclass(frozen=True)
class KeptLens:
    """A lens compositor that stays in the file (Set Up Relativistic Compositor's), for
    :func:`lens_compositor`: the map is read from its file, the group and node are named, the
    images are named ``<what> (<scene>)`` and (but the map) packed, their nodes labelled."""

    map_path: str  # the radiance-map file (multilayer, layer ``Starbow``)
    scene_name: str
    group_name: str
    node_name: str


def lens_compositor(scene, rmap, lut, *, name="Starbow Frame", rgb=None, kept=None):
    """A compositor running the Starbow Lens on ``rmap``'s basis maps.

    The inputs that do not change within a frame are set (maps, canvas, LUT image, with
    ``rgb`` (:class:`.frame.RGBChoice`) of the spectral model the RGB table image, and the
    varying-temperature map and table where ``rmap`` has them); the look (camera, β, effects,
    RGB model) is set per frame with :func:`..node_groups.lens.set_lens_inputs`.

    Without ``kept`` it is a frame's, temporary (:meth:`Compositor.remove` it): the maps are
    images made from ``rmap``'s arrays.  With ``kept`` (:class:`KeptLens`) it is set-up's: one
    Image node reads every pass of the map file ``kept.map_path``; :meth:`Compositor.keep` it.
    """
    names = rmap.names()
    basis = rgb_basis(rgb)
    varying = getattr(rmap, "varying", None)
    log_doppler = getattr(rmap, "log_doppler", None)
    parts = getattr(rmap, "moving", None) or {}
    moving_bases = [rmap.temperatures.index(t) for t in parts]
    group_name = {} if kept is None else {"name": kept.group_name}
    comp = Compositor(name, lambda: lens.build_lens_group(
        len(names), **group_name, basis_names=names, cross_terms=list(lut.flagged.any(axis=1)),
        rgb_basis=basis, varying=varying is not None, moving=log_doppler is not None,
        moving_bases=moving_bases),
        node_name=None if kept is None else kept.node_name)
    suffix = "" if kept is None else f" ({kept.scene_name})"
    pack = kept is not None

    def label(text):
        return None if kept is None else text

    try:
        # This order is set-up's node layout, top to bottom (frames' nodes go unseen).
        if basis is not None:
            feed_rgb_table(comp, rgb.table, f"Starbow RGB Table{suffix}", pack=pack,
                           label=label("Starbow RGB Table"))
        if kept is None:
            for n, m in zip(names, rmap.basis):
                comp.feed_array(n, f"Starbow Map {n}", m)
        else:
            src = _feed_map_file(comp, kept, names)
        w, h = camera_bridge.render_size(scene)
        canvas = node_images.new_canvas_image(w, h, f"Starbow Canvas{suffix}")
        comp.feed("Canvas", comp.own(canvas), label=label("Starbow Canvas"))
        lut_img = node_images.new_lut_image(lut, f"Starbow LUT{suffix}", pack=pack)
        comp.feed("LUT", comp.own(lut_img), label=label("Starbow LUT"))
        if varying is not None and kept is None:
            feed_varying(comp, varying, "Starbow Map")
        elif varying is not None:  # the map file's passes, and a packed table
            for name, socket in (("Varying", "Varying"), ("VaryingLogT", "Varying Log T")):
                _link_pass(comp, src, name, socket, kept.map_path)
            feed_planck_table(comp, f"Starbow Planck Table ({kept.scene_name})", pack=True,
                              label="Starbow Planck Table")
        if log_doppler is not None and kept is None:
            feed_log_doppler(comp, log_doppler, "Starbow Map")
            feed_moving_parts(comp, rmap.temperatures, names, parts, "Starbow Map")
        elif log_doppler is not None:
            _link_pass(comp, src, "MotionLogD", "Motion Log D", kept.map_path)
            for t, pass_name in zip(parts, rmap.moving_names()):
                _link_pass(comp, src, pass_name,
                           moving_part_socket(names[rmap.temperatures.index(t)]),
                           kept.map_path)
    except BaseException:
        comp.remove()
        raise
    return comp


def _feed_map_file(comp, kept, names):
    """One Image node on the map file (layer ``Starbow``) feeding every basis pass; returns
    the node."""
    path = kept.map_path
    img = comp.own(bpy.data.images.load(path, check_existing=False))
    img.name = f"Starbow Map ({kept.scene_name})"
    try:  # radiance, not colour: no view or colour-space transform, whatever the file's
        img.colorspace_settings.name = "Non-Color"
    except TypeError:  # pragma: no cover - a configuration without "Non-Color"
        pass
    if bpy.data.filepath:
        try:
            img.filepath = bpy.path.relpath(path)
        except ValueError:  # another drive (Windows)
            pass
    src = comp.feed(names[0], img, names[0], label="Starbow Map", layer=LAYER)
    for name in names[1:]:  # one Image node serves every pass of the map
        _link_pass(comp, src, name, name, path)
    return src


def _link_pass(comp, src, name, socket, path):
    out = src.outputs.get(name)
    if out is None:
        raise StarbowError(f"the map file {path} has no pass {name!r}")
    comp.tree.links.new(out, comp.node.inputs[socket])


def rgb_basis(rgb):
    """The group's ``rgb_basis`` for an :class:`.frame.RGBChoice` (None: no RGB block)."""
    if rgb is None or rgb.table is None:
        return None
    return rgb.basis


def feed_rgb_table(comp, table, name="Starbow RGB Table", *, pack=False, label=None):
    """Feed the spectral RGB model's table image to ``comp``'s ``RGB Table`` input."""
    img = comp.own(node_images.new_rgb_table_image(table, name, pack=pack))
    comp.feed("RGB Table", img, label=label)
    return img


def _refuse_non_finite(path, output):
    """A StarbowError when the EXR ``path`` (the temporary of ``output``) has a pixel that is
    infinite or NaN."""
    channels, _ = exr.read_exr(path)
    bad = None
    for arr in channels.values():
        wrong = ~np.isfinite(arr)
        bad = wrong if bad is None else bad | wrong
    n = int(bad.sum()) if bad is not None else 0
    if n:
        raise StarbowError(f"{n} pixel{'s' * (n != 1)} of {output} came out infinite or NaN, "
                           "beyond 32-bit floats: lower the exposure (nothing written)")


#: The stamp fields turned off for the overlay (only the note, Starbow's text, is shown).
_STAMP_FIELDS = ("date", "time", "render_time", "frame", "frame_range", "memory", "hostname",
                 "camera", "lens", "scene", "marker", "filename", "sequencer_strip")


def write_composite(scene, tree, output, overlay_text=None, *, finite_inputs=False):
    """Render ``tree`` as ``scene``'s (compositor-only) node group into ``output``, atomically.

    PNG goes through the scene's view transform; EXR is scene-linear float.  The file is
    written under a temporary name in its folder and renamed when complete, so it is never
    half-written; every scene setting changed for it is restored.  With ``finite_inputs``
    (every image the tree reads is finite) an EXR with an infinite or NaN pixel is refused, not
    written: 32-bit floats overflowed (an exposure too high for the frame's brightest light).

    Returns
    -------
    dict
        Seconds: ``composite``, ``write``.
    """
    r = scene.render
    ext = os.path.splitext(output)[1].lower()
    os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
    changes = Changes()
    with compat.compositor_only(scene, tree):
        try:
            changes.set(r, "use_compositing", True)
            changes.set(r, "use_sequencer", False)
            if overlay_text:
                changes.set(r, "use_stamp", True)
                changes.set(r, "use_stamp_note", True)
                changes.set(r, "stamp_note_text", overlay_text)
                # Legible on bright frames and at video sizes: white text on an opaque black band
                # (a translucent band over bright tunnel walls came out light grey), the font scaled
                # with the frame height (Blender's default: 12 px, 80 % grey on a 25 % black band).
                _, h = camera_bridge.render_size(scene)
                changes.set(r, "stamp_font_size", max(8, round(h / 28)))
                changes.set(r, "stamp_foreground", (1.0, 1.0, 1.0, 1.0))
                changes.set(r, "stamp_background", (0.0, 0.0, 0.0, 1.0))
                for k in _STAMP_FIELDS:
                    if hasattr(r, f"use_stamp_{k}"):
                        changes.set(r, f"use_stamp_{k}", False)
            if ext == ".exr":
                set_image_format(changes, r.image_settings, media_type="IMAGE",
                                 file_format="OPEN_EXR", color_depth="32", exr_codec="ZIP",
                                 color_mode="RGBA")
            else:
                set_image_format(changes, r.image_settings, media_type="IMAGE", file_format="PNG",
                                 color_depth="8", color_mode="RGB")
            t0 = time.perf_counter()
            with quiet_blender(stderr=True):  # headless OpenGL start-up noise (quiet.py)
                res = bpy.ops.render.render(scene=scene.name)
            t1 = time.perf_counter()
            if "FINISHED" not in res:
                raise StarbowError("the compositor did not finish")
            result = bpy.data.images["Render Result"]

            def save(tmp):  # the temporary is made after the render: it lives only briefly
                with quiet_blender():
                    result.save_render(filepath=tmp, scene=scene)
                if not os.path.getsize(tmp):
                    raise StarbowError(f"Blender wrote an empty file for {output}")
                if ext == ".exr" and finite_inputs:
                    _refuse_non_finite(tmp, output)

            atomic_write(output, save)
            return {"composite": t1 - t0, "write": time.perf_counter() - t1}
        finally:
            changes.restore()
