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

import functools
import os
import time
from contextlib import contextmanager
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
           "feed_lut", "feed_varying", "feed_planck_table", "planck_table", "feed_log_doppler",
           "feed_moving_parts", "follow_rgb_model", "clear_kept_parts", "write_composite",
           "tuned_allocator", "free_name", "PART_TAG", "IDLE_S", "ALLOCATOR_TUNING"]


#: Custom property marking the node group and images a compositor keeps for the next frame
#: (:class:`Compositor`'s ``reuse``); its value tells one set of them from the next.
PART_TAG = "starbow_frame_part"
#: Seconds a frame's kept parts stay after the last frame, in the interface (a background
#: process keeps them until it ends).
IDLE_S = 30.0


class _Parts:
    """The node group and images that compositors with the same ``reuse`` key share from frame
    to frame (one key at a time: a new key removes the old key's parts).

    Between frames they have no users (the frame's tree is removed), so a saved file never
    holds them.  They are found again by name and checked by :data:`PART_TAG`, never through
    kept references (a file load or an undo frees them).
    """

    def __init__(self):
        self.key = None
        self.token = None
        self.group = None
        self.images = {}  # role → image name
        self.content = {}  # role → the pixels last written (tables: rewritten only on change)
        self.staging = {}  # role → a flat float32 buffer kept for the next frame's pixels
        self.last_used = 0.0

    def _alive(self, collection, name):
        idb = collection.get(name) if name else None
        return idb if idb is not None and idb.get(PART_TAG) == self.token else None

    def clear(self):
        """Remove every kept part."""
        for name in self.images.values():
            img = self._alive(bpy.data.images, name)
            if img is not None:
                bpy.data.images.remove(img)
        group = self._alive(bpy.data.node_groups, self.group)
        if group is not None and group.users == 0:
            bpy.data.node_groups.remove(group)
        self.__init__()

    def group_for(self, key, build):
        """The kept group of ``key``, else a new one from ``build()`` (the old key's parts
        removed)."""
        group = self._alive(bpy.data.node_groups, self.group) if key == self.key else None
        if group is None:
            self.clear()
            self.key, self.token = key, f"{time.monotonic_ns():x}"
            group = build()
            group[PART_TAG] = self.token
            self.group = group.name
        return group

    def image(self, role, size, make, fill=None):
        """The kept image of ``role`` refilled by ``fill(img)`` where it has the ``size``,
        else a new one from ``make()``."""
        img = self._alive(bpy.data.images, self.images.get(role))
        if img is not None and tuple(img.size) == tuple(size):
            if fill is not None:
                fill(img)
            return img
        if img is not None:
            bpy.data.images.remove(img)
        self.content.pop(role, None)
        self.staging.pop(role, None)
        img = make()
        img[PART_TAG] = self.token
        self.images[role] = img.name
        return img

    def touch(self):
        self.last_used = time.monotonic()
        if not bpy.app.background and not bpy.app.timers.is_registered(_clear_idle_parts):
            bpy.app.timers.register(_clear_idle_parts, first_interval=IDLE_S)


_PARTS = _Parts()


def _clear_idle_parts():
    idle = time.monotonic() - _PARTS.last_used
    if idle < IDLE_S:
        return IDLE_S - idle
    _PARTS.clear()
    return None


def clear_kept_parts():
    """Remove the node group and images kept for the next frame (:class:`Compositor`'s
    ``reuse``); the next frame builds them again."""
    _PARTS.clear()
    if bpy.app.timers.is_registered(_clear_idle_parts):
        bpy.app.timers.unregister(_clear_idle_parts)


class Compositor:
    """A compositor tree running one node group on images.

    Parameters
    ----------
    name : str
        The tree's name (Blender makes it unique).
    group : callable
        ``group() -> bpy.types.NodeTree``: builds the group the tree runs.  It is called here,
        so every node group it creates (with its sub-groups) is one this compositor made.
    reuse : hashable, optional
        Keep the group and the images fed with :meth:`feed_array` / :meth:`feed_image` for the
        next compositor with the same key (the frames of one render): that one rewrites the
        images' pixels instead of making them and builds no group (building a group costs
        about as much as compositing a 1080p frame, making a 4096 × 2048 map image more).
        :meth:`remove` then removes only the tree; :func:`clear_kept_parts` the rest.

    :meth:`feed` connects an image to one of the group's inputs, :meth:`show` chooses which of
    its outputs the tree outputs, :meth:`write` renders the tree into a file.  Every image and
    node group made for it (:meth:`own`) is removed by :meth:`remove`; :meth:`keep` hands them
    to the file instead.
    """

    def __init__(self, name, group, *, node_name=None, reuse=None):
        self._reuse = reuse
        self._groups_before = set(bpy.data.node_groups.keys())
        self._images = []
        self.tree = None
        self.inputs_finite = True  # every array fed is finite (see write_composite)
        try:
            if reuse is not None:
                self.group = _PARTS.group_for(reuse, group)
                self._groups_before = set(bpy.data.node_groups.keys())  # kept: not this one's
            else:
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
        """Feed a float image made from ``array`` (``(H, W, C)``, top row first); with
        ``reuse``, the kept image of that input, its pixels rewritten."""
        self.inputs_finite = self.inputs_finite and bool(np.isfinite(array).all())

        def fill(img):
            parts = _PARTS
            parts.staging[socket] = node_images.set_float_pixels(img, array,
                                                                 parts.staging.get(socket))

        shape = np.shape(array)
        return self.feed_image(socket, (shape[1], shape[0]),
                               lambda: node_images.new_float_image(name, array), fill)

    def feed_image(self, socket, size, make, fill=None, *, label=None):
        """Feed the image ``make()`` makes (of ``size``, ``(width, height)``); with
        ``reuse``, the kept image of that input refilled by ``fill(img)`` instead."""
        if self._reuse is None:
            return self.feed(socket, self.own(make()), label=label)
        return self.feed(socket, _PARTS.image(socket, size, make, fill), label=label)

    def feed_table(self, socket, rows, make, *, label=None):
        """Feed a table image (LUT, RGB table, Planck table): ``rows`` its ``(H, W, 4)``
        pixels, bottom row first, as ``make()`` makes it; with ``reuse``, the kept one,
        rewritten only where the pixels changed."""
        rows = np.ascontiguousarray(rows, dtype=np.float32)

        def fill(img):
            old = _PARTS.content.get(socket)
            if old is None or not np.array_equal(old, rows):
                img.pixels.foreach_set(rows.ravel())
                _PARTS.content[socket] = rows

        def made():
            img = make()
            if self._reuse is not None:
                _PARTS.content[socket] = rows
            return img

        return self.feed_image(socket, (rows.shape[1], rows.shape[0]), made, fill, label=label)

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
        """Delete the tree, the node groups made with it and its images (with ``reuse``, only
        the tree: the group and images stay for the next frame)."""
        if self._reuse is not None:
            _PARTS.touch()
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


@functools.lru_cache(maxsize=4)
def planck_table(space):
    """The per-pixel temperature table of the working space ``space`` (built once per
    process: it does not change between frames; :func:`..core.vartemp.build_planck_table`)."""
    return vartemp.build_planck_table(space)


def feed_planck_table(comp, name, *, pack=False, label=None):
    """Feed the Planck table of the file's working space (:func:`planck_table`) to the
    *Varying Temperature* panel's ``Planck Table`` input and set its range; returns the image
    node."""
    table = planck_table(compat.working_space())
    src = comp.feed_table("Planck Table", node_images.planck_table_rows(table),
                          lambda: node_images.new_planck_table_image(table, name, pack=pack),
                          label=label)
    set_inputs(comp.node, {"Planck log T min": table.log_t_min,
                           "Planck log T max": table.log_t_max})
    return src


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


def lens_compositor(scene, rmap, lut, *, name="Starbow Frame", rgb=None, kept=None,
                    reuse=False):
    """A compositor running the Starbow Lens on ``rmap``'s basis maps.

    The inputs that do not change within a frame are set (maps, canvas, LUT image, with
    ``rgb`` (:class:`.frame.RGBChoice`) of the spectral model the RGB table image, and the
    varying-temperature map and table where ``rmap`` has them); the look (camera, β, effects,
    RGB model) is set per frame with :func:`..node_groups.lens.set_lens_inputs`.

    Without ``kept`` it is a frame's, temporary (:meth:`Compositor.remove` it): the maps are
    images made from ``rmap``'s arrays; with ``reuse`` the group and images stay for the next
    frame of the same kind (:class:`Compositor`'s ``reuse``: the frames of one render).  With
    ``kept`` (:class:`KeptLens`) it is set-up's: one Image node reads every pass of the map file
    ``kept.map_path``; :meth:`Compositor.keep` it.
    """
    names = rmap.names()
    basis = rgb_basis(rgb)
    varying = getattr(rmap, "varying", None)
    log_doppler = getattr(rmap, "log_doppler", None)
    parts = getattr(rmap, "moving", None) or {}
    moving_bases = [rmap.temperatures.index(t) for t in parts]
    cross = [bool(c) for c in lut.flagged.any(axis=1)]
    key = None
    if reuse and kept is None:
        key = ("lens", tuple(names), tuple(cross), basis, varying is not None,
               log_doppler is not None, tuple(moving_bases))

    def build():
        # A frame's group gets a name no group has (build_lens_group rebuilds one of its name
        # in place: set-up's, say); set-up names its own.
        group_name = kept.group_name if kept is not None else free_name(
            bpy.data.node_groups, "Starbow Frame Lens")
        return lens.build_lens_group(
            len(names), name=group_name, basis_names=names, cross_terms=cross,
            rgb_basis=basis, varying=varying is not None, moving=log_doppler is not None,
            moving_bases=moving_bases)

    comp = Compositor(name, build, node_name=None if kept is None else kept.node_name,
                      reuse=key)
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
        comp.feed_image("Canvas", (w, h), lambda: node_images.new_canvas_image(
            w, h, f"Starbow Canvas{suffix}"), label=label("Starbow Canvas"))
        feed_lut(comp, lut, f"Starbow LUT{suffix}", pack=pack, label=label("Starbow LUT"))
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


def free_name(collection, base):
    """``base``, else ``base 2``, ``base 3``…: the first name no item of ``collection`` has."""
    if base not in collection:
        return base
    k = 2
    while f"{base} {k}" in collection:
        k += 1
    return f"{base} {k}"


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
    """Feed the spectral RGB model's table image to ``comp``'s ``RGB Table`` input; returns
    the image node."""
    return comp.feed_table("RGB Table", node_images.rgb_table_atlas(table),
                           lambda: node_images.new_rgb_table_image(table, name, pack=pack),
                           label=label)


def feed_lut(comp, lut, name="Starbow LUT", *, pack=False, label=None):
    """Feed the Doppler LUT's image (:func:`..node_groups.images.new_lut_image`) to ``comp``'s
    ``LUT`` input; returns the image node."""
    return comp.feed_table("LUT", node_images.lut_rows(lut),
                           lambda: node_images.new_lut_image(lut, name, pack=pack), label=label)


#: Keep the compositor's freed image buffers for reuse while it renders (glibc only; see
#: :func:`tuned_allocator`).  Benchmarks switch it off to measure without it.
ALLOCATOR_TUNING = True

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_MMAP_MAX = -1, -3, -4
#: glibc's defaults once its dynamic thresholds have grown (the largest mmap threshold, twice
#: that kept at the heap's top), set back after a render in the interface.
_MMAP_THRESHOLD = 32 << 20
_TRIM_THRESHOLD = 64 << 20


@functools.lru_cache(maxsize=1)
def _libc():
    import ctypes  # lazy: only where the allocator is tuned (glibc)
    import ctypes.util
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        libc.malloc_trim.argtypes = (ctypes.c_size_t,)
        return libc
    except (OSError, AttributeError):
        return None


@contextmanager
def tuned_allocator():
    """While the compositor renders, keep the image buffers it frees for the ones it makes next.

    A 1080p float RGBA buffer is 32 MiB, glibc's largest mmap threshold: each one the CPU
    compositor makes is a fresh mapping whose pages fault in (zeroed) one by one and are
    unmapped again when freed, 15–20 % of a composite's CPU time on this project's machine.
    Inside, nothing is mapped and nothing freed goes back to the system; afterwards mapping
    is back on, and in the interface what is free is given back (``malloc_trim``); a
    background process (the command line, the farm) keeps it for its next frame.  glibc
    only (elsewhere, and with :data:`ALLOCATOR_TUNING` off, nothing changes).
    """
    libc = _libc() if ALLOCATOR_TUNING else None
    if libc is None:
        yield
        return
    libc.mallopt(_M_MMAP_MAX, 0)
    libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)
    try:
        yield
    finally:
        libc.mallopt(_M_MMAP_MAX, 65536)
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
        if not bpy.app.background:
            libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)
            libc.malloc_trim(0)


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
            with quiet_blender(stderr=True), tuned_allocator():  # quiet: headless GL noise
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
