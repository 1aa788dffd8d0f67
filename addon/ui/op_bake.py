# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Radiance Map (``starbow.bake``): capture the current frame's radiance map, or reuse it.

Also the few helpers all Starbow operators share: the capture settings read from the camera,
one-line error reports, and progress (the window manager's progress cursor in the UI, Starbow's
progress line on stderr in background mode).
"""

from __future__ import annotations

import os
import traceback

import bpy

from ..core.errors import StarbowError
from ..progress import ProgressLine

#: The modal Starbow render that is running, if any (only one at a time; others wait for it).
BUSY = [None]


def busy(cls):
    """True (and the poll message set on ``cls``) while a modal Starbow render is running."""
    if BUSY[0] is None:
        return False
    cls.poll_message_set("A Starbow render is running (Esc cancels it)")
    return True


def one_line(exc):
    """The first non-empty line of an exception's message."""
    for line in str(exc).splitlines():
        if line.strip():
            return line.strip()
    return type(exc).__name__


def run_reporting(op, fn):
    """Run ``fn()``; a failure becomes one ``ERROR`` report and ``{'CANCELLED'}``, never a
    traceback (``STARBOW_DEBUG=1`` prints the traceback of unexpected errors on stderr)."""
    try:
        return fn()
    except StarbowError as e:
        op.report({"ERROR"}, one_line(e))
    except Exception as e:  # noqa: BLE001 - the user gets one line, the console the details
        if os.environ.get("STARBOW_DEBUG"):
            traceback.print_exc()
        op.report({"ERROR"}, f"Starbow internal error: {type(e).__name__}: {one_line(e)}")
    return {"CANCELLED"}


def in_ui(context):
    """Whether the operator runs in Blender's interface (not background mode / the bpy module)."""
    return not bpy.app.background and context.window is not None


def check_engine(scene):
    """Refuse engines Starbow cannot capture with, in the interface's words."""
    from ..blender.pipeline import SUPPORTED_ENGINES

    if scene.render.engine not in SUPPORTED_ENGINES:
        raise StarbowError(f"render engine {scene.render.engine!r} is not supported: Starbow "
                           "captures with Cycles or Eevee (Render Properties › Render Engine)")


def frame_settings(cam, *, map_only=False):
    """The :class:`~..blender.pipeline.FrameSettings` of the camera's Starbow settings.

    ``map_only``: for baking a radiance map (the radiance-map method with a full capture,
    whatever the camera's Method and Capture say).
    """
    from ..blender import pipeline

    s = getattr(cam, "starbow", None)
    if s is None:
        return pipeline.FrameSettings()
    capture = "full" if map_only else s.capture
    settings = pipeline.FrameSettings(
        method="cubemap" if map_only else s.method, capture=capture,
        face_size=(s.face_size or None) if capture != "adaptive" else None,
        samples=s.samples or None)
    pipeline.check_method(settings)
    return settings


class Progress:
    """Progress of ``total`` steps: the progress cursor in the UI, a stderr line otherwise.

    Callable as the pipeline's ``progress(fraction, message)`` for the step under way.
    """

    def __init__(self, context, total):
        self.wm = context.window_manager
        self.total = max(1, int(total))
        self.done = 0
        self.ui = in_ui(context)
        self.line = None if self.ui else ProgressLine(self.total)
        if self.ui:
            self.wm.progress_begin(0, self.total)

    def __call__(self, fraction, message):
        if self.ui:
            self.wm.progress_update(self.done + max(0.0, min(1.0, float(fraction))))
        else:
            self.line(fraction, message)

    def step_done(self, message):
        self.done += 1
        if self.ui:
            self.wm.progress_update(self.done)
        else:
            self.line.step_done(message)

    def end(self):
        if self.ui:
            self.wm.progress_end()
            self.ui = False


def bake_current_frame(context, progress):
    """Bake (or reuse from the cache) the radiance map of the scene's current frame."""
    from ..blender import camera_bridge, pipeline

    scene = context.scene
    cam = camera_bridge.camera_object(scene)
    settings = frame_settings(cam, map_only=True)
    check_engine(scene)
    frame = scene.frame_current
    return pipeline.bake_frame(scene, frame, settings, progress=progress)


def describe_map(rmap):
    cache = rmap.info.get("cache", {})
    bases = ", ".join(f"{t:.0f} K" for t in rmap.temperatures)
    where = cache.get("path") or "not cached"
    return (f"frame {rmap.frame}: {rmap.width}×{rmap.height} radiance map, bases {bases}"
            f"{' (cached)' if cache.get('hit') else ''} → {where}")


class STARBOW_OT_bake(bpy.types.Operator):
    """Capture the radiance map of the current frame from the camera's position (six cube \
faces), or reuse the cached one; maps are kept in //starbow_cache/"""

    bl_idname = "starbow.bake"
    bl_label = "Bake Radiance Map"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and not busy(cls)

    def execute(self, context):
        def run():
            progress = Progress(context, 1)
            try:
                rmap = bake_current_frame(context, progress)
                msg = describe_map(rmap)
                progress.step_done(msg)
            finally:
                progress.end()
            for w in rmap.info.get("warnings", []):
                self.report({"WARNING"}, one_line(w))
            self.report({"INFO"}, f"Baked {msg}")
            return {"FINISHED"}

        return run_reporting(self, run)


CLASSES = (STARBOW_OT_bake,)
