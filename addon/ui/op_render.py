# SPDX-License-Identifier: GPL-3.0-or-later
"""Render Relativistic Image / Animation (``starbow.render_image``, ``starbow.render_animation``):
the operators over :class:`..blender.render_job.RenderJob` (the frames, where they go, which are
skipped).

In Blender's interface the operators are modal: a timer does one frame per tick, the progress
cursor counts the frames, Esc cancels (:meth:`..blender.render_job.RenderJob.cancel`; Blender
delivers the key between frames, while no frame renders): the frames already written stay, no
further frame is written, and no placeholder or temporary is left (a frame is written
atomically, so none is ever half written).  In background mode
(``blender -b file.blend --python-expr "import bpy; bpy.ops.starbow.render_animation()"``) and
in the ``bpy`` module, ``execute()`` renders synchronously and prints Starbow's progress line on
stderr (``starbow: [1/2] frame 1: β = (…), γ = … → path``).
"""

from __future__ import annotations

import bpy

from ..blender.progress import Progress, in_ui
from ..blender.render_job import RenderJob
from .common import (busy, one_line, running, run_reporting, set_running, set_status,
                     start_timer, stop_timer)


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
            job = RenderJob(scene, self.frames(scene), progress)
        except BaseException:
            progress.end()
            raise
        if progress.ui:  # outside the interface the progress line says it
            self.report({"INFO"}, f"Starbow {job.plan.describe()}")
        return job, progress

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
            if job.cancelled:
                self.report({"WARNING"}, f"Starbow render cancelled: {job.index} of "
                                         f"{job.total} frame(s) written and kept")
                return {"CANCELLED"}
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
        start_timer(self, context, 0.01)
        set_running(self)
        set_status(context, f"Starbow: rendering {self._job.total} frame(s), Esc cancels")
        return {"RUNNING_MODAL"}

    def _cancelled(self, context, job):
        self._stop(context)
        self.report({"WARNING"}, f"Starbow render cancelled: {job.index} of {job.total} "
                                 "frame(s) written and kept")
        return {"CANCELLED"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            return self._cancelled(context, job)
        if event.type != "TIMER" or event.timer != self._timer:
            return {"PASS_THROUGH"}
        result = run_reporting(self, job.step)
        if result == {"CANCELLED"}:
            self._stop(context)
            return result
        if job.cancelled:  # cancelled while the frame rendered: it was dropped
            return self._cancelled(context, job)
        for area in context.screen.areas if context.screen else ():
            if area.type == "IMAGE_EDITOR":
                area.tag_redraw()
        if job.done:
            self._stop(context)
            self._summary(job)
            return {"FINISHED"}
        set_status(context, f"Starbow: frame {job.frames[job.index]} "
                              f"({job.index + 1}/{job.total}), Esc cancels")
        return {"RUNNING_MODAL"}

    def cancel(self, context):  # the handler is removed (file loaded, window closed)
        self._stop(context)

    def _stop(self, context):
        stop_timer(self, context)
        if self._progress is not None:
            self._progress.end()
            self._progress = None
        if self._job is not None:
            self._job.finish()
        if running() is self:
            set_running(None)
        set_status(context, None)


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
