# SPDX-License-Identifier: GPL-3.0-or-later
"""The Starbow panels: *Starbow Relativity* in the camera's Object Data properties, *Starbow
Motion* in every other object's Object properties (its own velocity)."""

import bpy

from ..blender import compat, frame, props
from ..core import velocity as vel
from ..core.errors import StarbowError


class STARBOW_PT_camera(bpy.types.Panel):
    bl_label = "Starbow Relativity"
    bl_idname = "STARBOW_PT_camera"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "data"

    @classmethod
    def poll(cls, context):
        return context.camera is not None and context.object is not None and hasattr(
            context.object, "starbow")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = True
        obj = context.object
        s = obj.starbow
        layout.prop(s, "velocity_mode")
        if s.velocity_mode == "WORLD":
            layout.prop(s, "velocity")
        elif s.velocity_mode == "VIEW":
            layout.prop(s, "speed")
        else:
            layout.prop(s, "light_speed")
        try:
            v = props.evaluate_velocity(context.scene, obj, differentiate=False)
            box = layout.box()
            row = box.row()
            row.label(text=f"|β| = {v.speed:.6f}   γ = {v.gamma:.4f}")
            if s.velocity_mode == "MOTION":
                box.label(text="Baked by Set Up Relativistic Compositor", icon="INFO")
            if v.limited:
                box.label(text=f"At this frame {vel.keyed_limit_warning()}", icon="ERROR")
        except StarbowError as e:
            layout.label(text=str(e), icon="ERROR")
        layout.prop(s, "effects")
        layout.prop(s, "exposure")

        col = layout.column(heading="Spectrum")
        col.prop(s, "default_temperature")
        row = col.row()
        # Greyed out where the spectral model falls back to tint (another default temperature
        # than its table's, a working space without a table).
        t = s.default_temperature
        row.active = s.rgb_model == "tint" or frame.rgb_choice("spectral", [t], t).warning is None
        row.prop(s, "rgb_model")

        col = layout.column(heading="Capture")
        col.prop(s, "method")
        row = col.row()
        row.active = s.method != "direct"
        row.prop(s, "capture")
        row = col.row()
        row.active = s.method != "direct" and s.capture != "adaptive"
        row.prop(s, "face_size")
        col.prop(s, "samples")
        col.prop(s, "interpolation")

        col = layout.column(align=True)
        col.operator("starbow.setup_compositor", icon="NODETREE")
        tree = compat.compositor_group(context.scene)
        if tree is not None and "starbow_compositor" in tree:
            col.operator("starbow.remove_compositor", icon="X")
        col.operator("starbow.bake", icon="RENDER_STILL")
        row = col.row(align=True)
        row.operator("starbow.render_image", icon="RENDER_STILL")
        row.operator("starbow.render_animation", icon="RENDER_ANIMATION")

        col = layout.column(heading="Live Preview")
        col.prop(s, "live", text="Follow the Camera")
        sub = col.column(align=True)
        sub.active = s.live
        sub.prop(s, "live_face_size")
        sub.prop(s, "live_samples")
        col.operator("starbow.live_preview_range", icon="PREVIEW_RANGE")
        if s.live and tree is not None and "starbow_preview" in tree:
            col.label(text=f"Preview: {tree['starbow_preview']} (renders use the full "
                           "settings)", icon="INFO")


class STARBOW_PT_object_motion(bpy.types.Panel):
    """An object's own velocity (``obj.starbow.velocity``): docs/physics.md, "Objects that
    move"."""

    bl_label = "Starbow Motion"
    bl_idname = "STARBOW_PT_object_motion"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        ob = context.object
        return ob is not None and hasattr(ob, "starbow") and ob != context.scene.camera

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = True
        ob = context.object
        s = ob.starbow
        row = layout.row(align=True)
        row.prop_enum(s, "velocity_mode", "WORLD", text="World Vector")
        row.prop_enum(s, "velocity_mode", "MOTION", text="Object Motion")
        cam = context.scene.camera
        light_speed = cam.starbow.light_speed if cam is not None and hasattr(
            cam, "starbow") else s.light_speed
        if s.velocity_mode == "MOTION":
            layout.label(text=f"β = own motion / the camera's Speed of Light "
                              f"({light_speed:g} units/s)", icon="INFO")
        else:
            layout.prop(s, "velocity")
        try:
            v = props.evaluate_velocity(context.scene, ob, differentiate=False,
                                        light_speed=light_speed)
        except StarbowError as e:
            layout.label(text=str(e), icon="ERROR")
            return
        box = layout.box()
        if s.velocity_mode == "MOTION":
            box.label(text="|β| and γ are computed from the motion when rendering")
        else:
            box.label(text=f"|β| = {v.speed:.6f}   γ = {v.gamma:.4f}")
        if v.limited:
            box.label(text=f"Above the limit |β| = {props.LIMIT}: a render refuses it "
                           "(keyed values are limited)", icon="ERROR")


CLASSES = (STARBOW_PT_camera, STARBOW_PT_object_motion)
