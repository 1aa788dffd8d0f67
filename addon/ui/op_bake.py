# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Radiance Map (``starbow.bake``): capture the current frame's radiance map, or reuse it."""

from __future__ import annotations

import bpy

from ..blender.pipeline import bake_current_frame, describe_map
from ..blender.progress import Progress
from .common import busy, one_line, run_reporting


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
                rmap = bake_current_frame(context.scene, progress)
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
