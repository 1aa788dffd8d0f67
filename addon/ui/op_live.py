# SPDX-License-Identifier: GPL-3.0-or-later
"""The live preview's operators: ``starbow.live_preview`` (started by the Live toggle, the
timer that ticks the scene's :class:`..blender.live.LiveSession`) and Preview Range
(``starbow.live_preview_range``, a :class:`..blender.live.RangeJob` run by a timer, or at
once in background mode).  What Live does is :mod:`..blender.live`.
"""

from __future__ import annotations

import bpy

from ..blender import camera_bridge, live
from ..blender.progress import in_ui
from .common import run_reporting, set_status, start_timer, stop_timer

#: Timer period of the Live and Preview Range operators, seconds.
TICK_S = 0.02


class STARBOW_OT_live_preview(bpy.types.Operator):
    """Run the live preview's timer (started by the Live toggle): re-capture the map at \
preview resolution when the frame changes or the camera moves"""

    bl_idname = "starbow.live_preview"
    bl_label = "Starbow Live Preview"
    bl_options = {"INTERNAL"}

    _timer = None
    _shown_status = None

    def invoke(self, context, event):
        s = live.session_for(context.scene)
        if s is None or not in_ui(context):
            return {"CANCELLED"}
        s.operator = self
        self._scene = context.scene.name
        start_timer(self, context, TICK_S)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        s = live.session_named(self._scene)
        if s is None or getattr(s, "operator", None) is not self:
            self._end(context)
            return {"FINISHED"}
        if event.type != "TIMER" or event.timer != self._timer:
            return {"PASS_THROUGH"}
        result = run_reporting(self, s.tick)
        if result == {"CANCELLED"}:  # an error: Live goes off, the scene comes back
            self._end(context)
            s.cam.starbow.live = False
            return {"CANCELLED"}
        text = s.status if result not in ("cached", "waiting") else None
        if text != self._shown_status:  # the status bar is redrawn only when it changes
            set_status(context, text)
            self._shown_status = text
        if result in ("done", "cached"):
            for area in context.screen.areas if context.screen else ():
                if area.type == "VIEW_3D":
                    area.tag_redraw()
        return {"PASS_THROUGH"}

    def cancel(self, context):
        self._end(context)

    def _end(self, context):
        stop_timer(self, context)
        set_status(context, None)


class STARBOW_OT_live_preview_range(bpy.types.Operator):
    """Capture the live preview's map of every frame of the scene range in the background \
(Esc cancels and keeps the frames done), so that playback shows the relativistic view from \
cached maps at the compositor's speed; turns Live on"""

    bl_idname = "starbow.live_preview_range"
    bl_label = "Preview Range"
    bl_options = {"REGISTER"}

    _timer = None
    _job = None

    @classmethod
    def poll(cls, context):
        if context.scene is None or context.scene.camera is None:
            return False
        if live.range_running():
            cls.poll_message_set("A Preview Range is running (Esc cancels it)")
            return False
        return True

    def _start(self, context):
        scene = context.scene
        cam = camera_bridge.camera_object(scene)
        if not cam.starbow.live:
            cam.starbow.live = True
        frames = range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step))
        return live.RangeJob(scene, frames, context)

    def execute(self, context):  # background mode, scripts: synchronous
        def run():
            job = self._start(context)
            try:
                while not job.done:
                    job.step()
            finally:
                job.finish()
            self.report({"INFO"}, f"Preview Range: {len(job.made)} map(s) captured, "
                                  f"{len(job.reused)} cached")
            return {"FINISHED"}

        return run_reporting(self, run)

    def invoke(self, context, event):
        if not in_ui(context):
            return self.execute(context)
        result = run_reporting(self, lambda: self._start(context))
        if result == {"CANCELLED"}:
            return result
        self._job = result
        start_timer(self, context, TICK_S)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "TIMER" and event.timer != self._timer:
            return {"PASS_THROUGH"}
        job = self._job
        result = run_reporting(self, lambda: job.handle(context, event))
        if result == {"CANCELLED"} or job.done:
            self._end(context)
            done = len(job.made) + len(job.reused)
            self.report({"INFO"} if job.done else {"WARNING"},
                        f"Preview Range: {done} of {len(job.frames)} frame(s) ready")
            return result
        set_status(context, job.status())
        return result

    def cancel(self, context):
        self._end(context)

    def _end(self, context):
        stop_timer(self, context)
        if self._job is not None:
            self._job.finish()
        set_status(context, None)


CLASSES = (STARBOW_OT_live_preview, STARBOW_OT_live_preview_range)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    live.add_handlers()


def unregister():
    live.remove_handlers()
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
