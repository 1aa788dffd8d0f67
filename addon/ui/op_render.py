# SPDX-License-Identifier: GPL-3.0-or-later
"""Render Relativistic Image / Animation (``starbow.render_image``, ``starbow.render_animation``).

Each frame goes through :func:`..blender.pipeline.render_frame` (capture or cached map →
compositor lens → file) into the scene's output path, ``scene.render.filepath`` with Blender's
numbering (``####`` → the frame; no ``#``: four digits appended).  Starbow writes PNG, or
OpenEXR (float) when the scene's file format is OpenEXR.

In Blender's interface the operators are modal: a timer does one frame per tick, the progress
cursor counts the frames, Esc cancels between frames (the frames already written stay; a frame
is written atomically, so none is ever half written).  In background mode
(``blender -b file.blend --python-expr "import bpy; bpy.ops.starbow.render_animation()"``) and
in the ``bpy`` module, ``execute()`` renders synchronously and prints Starbow's progress line on
stderr (``starbow: [1/2] frame 1: β = (…), γ = … → path``).
"""

from __future__ import annotations

import os

import bpy

from ..blender import camera_bridge, pipeline
from ..blender.frame import resolve_engine
from ..core.errors import StarbowError
from ..core.frame_files import clean_stale_temporaries, plan_frame
from ..core.settings import check_output
from .common import (Progress, busy, check_engine, frame_settings, in_ui, one_line, running,
                     run_reporting, set_running)

#: Image extensions Blender may append that Starbow replaces by its own (.png / .exr).
_IMAGE_EXTS = (".png", ".exr", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga", ".webp",
               ".hdr", ".jp2", ".j2c", ".cin", ".dpx", ".rgb", ".sgi")


def output_path(scene, frame):
    """The file of ``frame``: ``scene.render.frame_path`` with ``.exr`` for the OpenEXR formats,
    else ``.png``; an absolute path."""
    path = bpy.path.abspath(scene.render.frame_path(frame=int(frame)))
    want = ".exr" if scene.render.image_settings.file_format.startswith("OPEN_EXR") else ".png"
    root, ext = os.path.splitext(path)
    if ext.lower() in _IMAGE_EXTS:
        path = root
    return os.path.abspath(path + want)


class RenderJob:
    """The frames of one render, one unit of work (a whole frame) per :meth:`step`.

    Checks what can be checked before the first frame (camera, engine, settings, output
    folder); :meth:`finish` puts the scene back on the frame it was on.
    """

    def __init__(self, scene, frames, progress=None):
        self.scene = scene
        self.frames = list(frames)
        if not self.frames:
            raise StarbowError("the scene's frame range is empty")
        cam = camera_bridge.camera_object(scene)
        camera_bridge.camera_model(scene, cam)
        check_engine(scene)
        self.settings = frame_settings(cam)
        resolve_engine(scene, self.settings)
        self.outputs = [output_path(scene, f) for f in self.frames]
        if len(set(self.outputs)) < len(self.outputs):
            raise StarbowError(f"the output path {scene.render.filepath!r} gives every frame "
                               "the same file: add #### for the frame number")
        check_output(self.outputs[0], exts=(".png", ".exr"))
        # Blender's Output Properties › Output: Overwrite off keeps complete frames (and those
        # another machine has a placeholder on), Placeholders claims each frame first.
        self.skip_existing = not scene.render.use_overwrite
        self.placeholders = bool(scene.render.use_placeholder)
        self.skipped = []
        for folder in sorted({os.path.dirname(p) for p in self.outputs}):
            clean_stale_temporaries(folder)
        self.progress = progress
        self.index = 0
        self.results = []
        self.warnings = []
        self._frame = (scene.frame_current, scene.frame_subframe)
        self._finished = False

    @property
    def total(self):
        return len(self.frames)

    @property
    def done(self):
        return self.index >= len(self.frames)

    def step(self):
        """Render the next frame; returns its :class:`~..core.settings.FrameResult`, or None
        when the frame is skipped (its file is complete, or another process claimed it)."""
        f, path = self.frames[self.index], self.outputs[self.index]
        action, claim = plan_frame(path, skip_existing=self.skip_existing,
                                   placeholders=self.placeholders)
        if action == "skip":
            self.index += 1
            self.skipped.append(f)
            if self.progress is not None:
                self.progress.step_done(f"frame {f}: skipped, {claim} ({path})")
            return None
        try:
            res = pipeline.render_frame(self.scene, f, path, self.settings,
                                        progress=self.progress)
        finally:
            if claim is not None:
                claim.release()
        self.index += 1
        self.results.append(res)
        self.warnings += [w for w in res.warnings if w not in self.warnings]
        if self.progress is not None:
            self.progress.step_done(res.message())
        return res

    def finish(self):
        """Back to the frame the scene was on (once)."""
        if not self._finished:
            self._finished = True
            try:
                self.scene.frame_set(self._frame[0], subframe=self._frame[1])
            except ReferenceError:  # the scene is gone (a file was loaded)
                pass


class _RenderOperator:
    """Shared by the two render operators: synchronous ``execute``, modal ``invoke``."""

    bl_options = {"REGISTER"}

    _job = None
    _timer = None
    _progress = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None and not busy(cls)

    def frames(self, scene):  # pragma: no cover - overridden
        raise NotImplementedError

    def _start(self, context):
        scene = context.scene
        progress = Progress(context, len(self.frames(scene)))
        try:
            return RenderJob(scene, self.frames(scene), progress), progress
        except BaseException:
            progress.end()
            raise

    def _summary(self, job):
        for w in job.warnings:
            self.report({"WARNING"}, one_line(w))
        if job.total == 1:
            self.report({"INFO"}, f"{'Kept' if job.skipped else 'Saved'} {job.outputs[0]}")
        else:
            kept = f" ({len(job.skipped)} kept as they were)" if job.skipped else ""
            self.report({"INFO"}, f"Saved {job.index - len(job.skipped)} frames{kept}: "
                                  f"{job.outputs[0]} … {job.outputs[-1]}")

    # -- synchronous (background mode, scripts) ------------------------------------------------
    def execute(self, context):
        def run():
            job, progress = self._start(context)
            try:
                while not job.done:
                    job.step()
            finally:
                job.finish()
                progress.end()
            self._summary(job)
            return {"FINISHED"}

        return run_reporting(self, run)

    # -- modal (the interface) --------------------------------------------------------------
    def invoke(self, context, event):
        if not in_ui(context):
            return self.execute(context)
        result = run_reporting(self, lambda: self._start(context))
        if result == {"CANCELLED"}:
            return result
        self._job, self._progress = result
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        set_running(self)
        self._status(context, f"Starbow: rendering {self._job.total} frame(s), Esc cancels")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            n = job.index
            self._stop(context)
            self.report({"WARNING"}, f"Starbow render cancelled: {n} of {job.total} frame(s) "
                                     "written and kept")
            return {"CANCELLED"}
        if event.type != "TIMER" or event.timer != self._timer:
            return {"PASS_THROUGH"}
        result = run_reporting(self, job.step)
        if result == {"CANCELLED"}:
            self._stop(context)
            return result
        for area in context.screen.areas if context.screen else ():
            if area.type == "IMAGE_EDITOR":
                area.tag_redraw()
        if job.done:
            self._stop(context)
            self._summary(job)
            return {"FINISHED"}
        self._status(context, f"Starbow: frame {job.frames[job.index]} "
                              f"({job.index + 1}/{job.total}), Esc cancels")
        return {"RUNNING_MODAL"}

    def cancel(self, context):  # the handler is removed (file loaded, window closed)
        self._stop(context)

    def _stop(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self._progress is not None:
            self._progress.end()
            self._progress = None
        if self._job is not None:
            self._job.finish()
        if running() is self:
            set_running(None)
        self._status(context, None)

    @staticmethod
    def _status(context, text):
        ws = getattr(context, "workspace", None)
        if ws is not None:
            try:
                ws.status_text_set(text)
            except (AttributeError, RuntimeError, TypeError):
                pass


class STARBOW_OT_render_image(_RenderOperator, bpy.types.Operator):
    """Render what the moving camera sees at the current frame into the output path \
(Output Properties); Image Editor › Render Result shows it"""

    bl_idname = "starbow.render_image"
    bl_label = "Render Relativistic Image"

    def frames(self, scene):
        return [scene.frame_current]


class STARBOW_OT_render_animation(_RenderOperator, bpy.types.Operator):
    """Render the scene's frame range as the moving camera sees it, one file per frame in \
the output path (#### is the frame number); Esc cancels and keeps the frames written"""

    bl_idname = "starbow.render_animation"
    bl_label = "Render Relativistic Animation"

    def frames(self, scene):
        return list(range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step)))


CLASSES = (STARBOW_OT_render_image, STARBOW_OT_render_animation)
