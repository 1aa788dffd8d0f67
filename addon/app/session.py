# SPDX-License-Identifier: GPL-3.0-or-later
"""Start Blender as a Python module and open a .blend: the one way the command line, the farm's
workers and the demo get a scene.

bpy is imported here, when a command first needs it, never at import time: argument errors and
``starbow --help`` answer without loading Blender.
"""

from __future__ import annotations

import os

from ..blender import quiet
from ..core import cleanup
from ..core.errors import StarbowError, first_line
from ..core.settings import check_writable_folder
from ..core.blendfile import blend_file_version, read_blend_header


_TRACKED = set()  # Blender's session folders tracked for removal (core.cleanup)


def start_bpy():
    """Import bpy, keep Blender's console chatter quiet, and register the add-on (idempotent)."""
    import bpy  # lazily: importing bpy takes seconds

    from ..registration import register  # the operators and panels: bpy

    quiet.enable()
    if not hasattr(bpy.types.Object, "starbow"):
        register()
    session_dir = bpy.app.tempdir.rstrip("/\\")
    if os.path.basename(session_dir).startswith("blender_") and session_dir not in _TRACKED:
        # Blender's own temporary folder, which it removes at a normal exit: removed by a
        # process that is stopped (core.cleanup) too.
        _TRACKED.add(session_dir)
        cleanup.track(session_dir)
    return bpy


def open_blend(path):
    """Load ``path`` as the current file (the add-on registered first, so drivers see it).

    Its maps are cached by the file's content hash (:func:`..blender.cache.mark_file_backed`):
    nothing but Starbow changes the scene of a file opened this way.

    Raises
    ------
    StarbowError
        Blender cannot open the file (the first line of Blender's reason).
    """
    bpy = start_bpy()
    from ..blender import cache  # Blender glue: bpy, started above

    try:
        saved_by = blend_file_version(read_blend_header(path) or b"")
    except (OSError, EOFError, ValueError):
        saved_by = None
    if saved_by is not None and saved_by > tuple(bpy.app.version[:2]):
        raise StarbowError(
            f"{path} was saved by Blender {saved_by[0]}.{saved_by[1]}, newer than this Blender "
            f"{bpy.app.version_string}: render it with Blender {saved_by[0]}.{saved_by[1]} or "
            "newer (bash setup.sh sets up the newest supported one)")

    try:
        with quiet.quiet_blender():
            bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    except RuntimeError as e:
        msg = first_line(str(e).strip().splitlines()[-1]) if str(e).strip() else "unknown error"
        raise StarbowError(f"cannot open {path}: {msg}") from None
    cache.mark_file_backed(bpy.data.filepath)
    return bpy.context.scene


def missing_files():
    """One line for each linked library and image file the open .blend reads but that is not
    on disk (Blender opens such a file anyway and renders the missing parts pink or not at
    all); empty when nothing is missing.

    Images packed into the file, generated ones and image sequences / UDIM tiles (whose path is
    a pattern) are not checked.
    """
    import bpy  # started by open_blend

    lines = []
    for lib in bpy.data.libraries:
        path = bpy.path.abspath(lib.filepath)
        if getattr(lib, "is_missing", False) or not os.path.isfile(path):
            lines.append(f"the linked library {lib.filepath!r} is missing ({path}): what it "
                         "links is left out of the render")
    for img in bpy.data.images:
        if img.source != "FILE" or not img.filepath or img.packed_file is not None:
            continue
        path = bpy.path.abspath(img.filepath, library=img.library)
        if not os.path.isfile(path):
            lines.append(f"the image {img.name!r} is missing ({path}): it renders pink")
    return lines


def check_scene(scene, settings, method=None):
    """What the open scene and the settings alone decide, checked once before any frame renders
    (the command line, and on the farm one worker before any frame is sent): a camera Starbow
    can model, an engine that renders ``settings.method``, and — for the radiance-map method
    (``method``: the shot's plan's, :func:`..blender.shot.plan_shot`; else
    ``settings.method``) — a map cache it can write
    (:func:`..core.settings.check_writable_folder`: nothing is created).

    Raises
    ------
    StarbowError
        The first of these that fails, in the words the frame's render would use.
    """
    # Blender glue: bpy, started by open_blend.
    from ..blender import cache, camera_bridge, frame

    camera_bridge.camera_model(scene, camera_bridge.camera_object(scene))
    frame.resolve_engine(scene, settings)
    if (method or settings.method) != "direct":
        check_writable_folder(settings.cache_dir or cache.cache_dir_for(scene), cache.CACHE_WHAT)
