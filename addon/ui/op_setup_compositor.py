# SPDX-License-Identifier: GPL-3.0-or-later
"""Set Up Relativistic Compositor (``starbow.setup_compositor``) and its undo,
Remove Relativistic Compositor (``starbow.remove_compositor``): the operators over
:mod:`..blender.compositor_setup` (what the set-up makes, and how it is driven by the camera),
plus the viewports' compositor switch.
"""

from __future__ import annotations

import bpy

from ..blender import compositor_setup
from ..core.errors import StarbowError
from .common import busy, one_line, run_reporting


def _set_viewports(context, value, only_from):
    wm = context.window_manager
    n = 0
    for win in getattr(wm, "windows", []):
        for area in win.screen.areas:
            if area.type != "VIEW_3D":
                continue
            for space in area.spaces:
                if space.type == "VIEW_3D" and space.shading.use_compositor in only_from:
                    space.shading.use_compositor = value
                    area.tag_redraw()
                    n += 1
    return n


class STARBOW_OT_setup_compositor(bpy.types.Operator):
    """Bake the current frame's radiance map and make the scene's compositor the relativistic \
lens, driven by the camera (β, rotation, exposure, focal length): F12 and the viewport \
compositor then show it without rendering the scene again. Run it again after changing \
Effects, Interpolation, RGB Colour, the resolution or the camera's position"""

    bl_idname = "starbow.setup_compositor"
    bl_label = "Set Up Relativistic Compositor"
    bl_options = {"REGISTER", "UNDO"}

    viewport: bpy.props.BoolProperty(
        name="Viewport Preview",
        description="Turn on the viewport compositor in the camera view of 3D viewports "
                    "(Viewport Shading › Compositor: Camera)",
        default=True,
    )

    @classmethod
    def poll(cls, context):
        return context.scene is not None and not busy(cls)

    def execute(self, context):
        def run():
            made = compositor_setup.setup_compositor(context)
            if self.viewport:
                _set_viewports(context, "CAMERA", ("DISABLED",))
            for w in list(made.rmap.info.get("warnings", [])) + made.rgb_warnings:
                self.report({"WARNING"}, one_line(w))
            if not bpy.data.filepath:
                self.report({"WARNING"}, "The .blend is not saved: the radiance map is in the "
                                         f"temporary folder ({made.path}); save and set up "
                                         "again to keep it next to the file")
            self.report({"INFO"}, f"{made.tree.name}: frame {made.rmap.frame}, "
                                  f"{len(made.rmap.temperatures)} bases; set up again after "
                                  "changing Effects, Interpolation, RGB Colour, resolution or "
                                  "camera position")
            return {"FINISHED"}

        return run_reporting(self, run)


class STARBOW_OT_remove_compositor(bpy.types.Operator):
    """Remove the Starbow Compositor and give the scene back the compositor node group it \
had before set-up"""

    bl_idname = "starbow.remove_compositor"
    bl_label = "Remove Relativistic Compositor"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and not busy(cls)

    def execute(self, context):
        def run():
            scene = context.scene
            if not compositor_setup.compositor_trees(scene):
                raise StarbowError(f"scene {scene.name!r} has no Starbow Compositor")
            previous = compositor_setup.remove_compositor(scene)
            _set_viewports(context, "DISABLED", ("CAMERA",))
            self.report({"INFO"}, "Removed the Starbow Compositor; the compositor is "
                                  + (f"{previous.name!r} again" if previous else "empty again"))
            return {"FINISHED"}

        return run_reporting(self, run)


CLASSES = (STARBOW_OT_setup_compositor, STARBOW_OT_remove_compositor)
