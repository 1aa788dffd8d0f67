# SPDX-License-Identifier: GPL-3.0-or-later
"""Temporary changes to a scene, and the guarantee that they are undone.

Every temporary change Starbow makes to the user's scene (a capture's camera and render
settings, light groups, AOVs, the compositor of one frame) goes through one :class:`Changes`
stack, which undoes them in reverse order however the work ends, so "everything is restored"
is a property of the code's shape rather than of each caller's care.
"""

from __future__ import annotations

import bpy

__all__ = ["Changes", "pick_view_layer", "unique_name", "set_image_format", "render_settings",
           "MULTILAYER_EXR"]


class Changes:
    """A stack of undo actions, run in reverse order by :meth:`restore`.

    :meth:`set` changes an attribute and records how to put it back (nothing is recorded when
    it already has that value); :meth:`push` records any other undo action.
    """

    def __init__(self):
        self._undo = []

    def set(self, obj, attr, value):
        old = getattr(obj, attr)
        if isinstance(old, bpy.types.bpy_prop_array):
            old = tuple(old)  # a live view of the property: keep its value, not the view
        if old == value:
            return
        setattr(obj, attr, value)
        self._undo.append(lambda: setattr(obj, attr, old))

    def push(self, fn):
        self._undo.append(fn)

    def restore(self):
        """Run every undo action (the newest first); the first failure is raised at the end.

        Raises
        ------
        RuntimeError
            Some settings could not be restored (the others are).
        """
        errors = []
        while self._undo:
            fn = self._undo.pop()
            try:
                fn()
            except Exception as exc:  # keep restoring the rest
                errors.append(exc)
        if errors:
            raise RuntimeError(f"Starbow could not restore {len(errors)} scene setting(s): "
                               f"{errors[0]}")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.restore()
        return False


#: Float multilayer EXR (lossless ZIP) as Blender writes captures and passes.
MULTILAYER_EXR = dict(media_type="MULTI_LAYER_IMAGE", file_format="OPEN_EXR_MULTILAYER",
                      color_depth="32", exr_codec="ZIP", color_mode="RGBA")
_IMAGE_KEYS = ("media_type", "file_format", "color_depth", "exr_codec", "color_mode")


def set_image_format(changes, settings, **values):
    """Set ``settings`` (``ImageFormatSettings``) to ``values``, restored by ``changes``.

    The format's fields depend on each other (``media_type`` first, then the file format, and
    a colour depth the format allows), so they are saved and restored together, in order.
    """
    keep = {k: getattr(settings, k) for k in _IMAGE_KEYS}

    def restore():
        for k in _IMAGE_KEYS:
            try:
                setattr(settings, k, keep[k])
            except (TypeError, ValueError, AttributeError):
                pass

    changes.push(restore)
    for k in _IMAGE_KEYS:
        if k in values:
            setattr(settings, k, values[k])


def pick_view_layer(scene, view_layer=None):
    """The view layer to render: ``view_layer`` (or its name), else the context's if ``scene``
    is the context's scene, else the first used one.

    Raises
    ------
    ValueError
        ``scene`` has no view layer of that name.
    """
    if isinstance(view_layer, str):
        vl = scene.view_layers.get(view_layer)
        if vl is None:
            raise ValueError(f"scene {scene.name!r} has no view layer {view_layer!r}")
        return vl
    if view_layer is not None:
        return view_layer
    ctx = getattr(bpy.context, "view_layer", None)
    if bpy.context.scene == scene and ctx is not None:
        return ctx
    return next((vl for vl in scene.view_layers if vl.use), scene.view_layers[0])


def unique_name(names, wanted):
    """``wanted``, or ``wanted_2``, ``wanted_3``… whichever is not in ``names``."""
    name, k = wanted, 1
    while name in names:
        k += 1
        name = f"{wanted}_{k}"
    return name


def render_settings(changes, scene, engine, samples, res_x, res_y, path, *, longest_path=None,
                    persistent_data=True):
    """Make ``scene`` render plain float multilayer EXR passes of ``res_x × res_y`` to ``path``.

    Everything that would change the pixels or write other files is turned off (border,
    transparency, motion blur, compositing, sequencer, stereo, Freestyle, stamps,
    placeholders); ``samples`` (None: the scene's) and Cycles' persistent data are set.  All of
    it is restored by ``changes``.

    ``longest_path``: the longest file path these renders will use.  ``RenderSettings.filepath``
    is a fixed-size char array saved whole in the .blend: restoring a shorter path would leave
    the rest of ours after its NUL (a random temporary name) and make every capture change the
    saved state, so a constant of that length is written before the old path is restored.
    """
    r = scene.render
    changes.set(r, "engine", engine)
    changes.set(r, "resolution_x", res_x)
    changes.set(r, "resolution_y", res_y)
    changes.set(r, "resolution_percentage", 100)
    changes.set(r, "pixel_aspect_x", 1.0)
    changes.set(r, "pixel_aspect_y", 1.0)
    for attr in ("use_border", "film_transparent", "use_motion_blur", "use_compositing",
                 "use_sequencer", "use_multiview", "use_freestyle", "use_stamp",
                 "use_placeholder"):
        changes.set(r, attr, False)
    changes.set(r, "use_overwrite", True)
    changes.set(r, "use_file_extension", True)
    changes.set(r, "filepath", path)
    filler = "-" * max(len(path), longest_path or 0)
    changes.push(lambda: setattr(r, "filepath", filler))
    set_image_format(changes, r.image_settings, **MULTILAYER_EXR)
    if engine == "CYCLES":
        changes.set(r, "use_persistent_data", persistent_data)
        if samples is not None:
            changes.set(scene.cycles, "samples", int(samples))
            changes.set(scene.cycles, "use_layer_samples", "IGNORE")
    elif samples is not None:
        changes.set(scene.eevee, "taa_render_samples", int(samples))
