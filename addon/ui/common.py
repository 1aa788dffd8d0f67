# SPDX-License-Identifier: GPL-3.0-or-later
"""What every Starbow operator shares: the camera's frame settings, one-line error reports,
progress (the window manager's progress cursor in the UI, Starbow's progress line on stderr in
background mode), the one-render-at-a-time guard, and baking the current frame."""

from __future__ import annotations

import os
import traceback

import bpy

from ..blender import camera_bridge, pipeline
from ..core.errors import StarbowError, first_line
from ..core.progress import ProgressLine
from ..core.settings import FrameSettings, check_engine as check_engine_id

#: The modal Starbow render that is running, if any (only one at a time; others wait for it).
_RUNNING = {"job": None}


def set_running(owner):
    """Record ``owner`` as the modal render that is running (None: none)."""
    _RUNNING["job"] = owner


def running():
    """The modal Starbow render that is running, or None."""
    return _RUNNING["job"]


def busy(cls):
    """True (and the poll message set on ``cls``) while a modal Starbow render is running."""
    if _RUNNING["job"] is None:
        return False
    cls.poll_message_set("A Starbow render is running (Esc cancels it)")
    return True


#: The first non-empty line of an exception's message.
one_line = first_line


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
    check_engine_id(scene.render.engine)


def frame_settings(cam, *, map_only=False):
    """The :class:`~..core.settings.FrameSettings` of the camera's Starbow settings.

    ``map_only``: for baking a radiance map (the radiance-map method with a full capture,
    whatever the camera's Method and Capture say).
    """
    s = getattr(cam, "starbow", None)
    if s is None:
        return FrameSettings()
    capture = "full" if map_only else s.capture
    return FrameSettings(
        method="cubemap" if map_only else s.method, capture=capture,
        face_size=(s.face_size or None) if capture != "adaptive" else None,
        samples=s.samples or None)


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
