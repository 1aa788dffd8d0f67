# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's settings on camera objects: ``cam.starbow`` (saved in the .blend, keyframeable)."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty)

from bpy_extras import anim_utils

from ..core import rgb_model
from ..core import velocity as vel
from ..core.settings import EXPOSURE_MAX, EXPOSURE_MIN

LIMIT = vel.BETA_LIMIT


def _sync(self, context):
    """Tag the camera for the depsgraph: Blender 5.0 does not re-sync an object's evaluated copy
    when a Python-defined property changes, and the compositor's drivers read that copy."""
    self.id_data.update_tag()


#: Called as ``fn(camera_object, context)`` when a camera's ``starbow.live`` changes; the Live
#: operator's module adds its listener when it registers.
LIVE_LISTENERS = []


def _live_changed(settings, context):
    for fn in list(LIVE_LISTENERS):
        fn(settings.id_data, context)


class StarbowCameraSettings(bpy.types.PropertyGroup):
    """Relativistic camera settings (``Object.starbow``)."""

    velocity_mode: EnumProperty(
        name="Velocity",
        items=(
            ("WORLD", "World Vector", "The world-frame velocity over c, β, as a vector"),
            ("VIEW", "Along View", "A speed β along the camera's view direction"),
            ("MOTION", "Camera Motion",
             "β from the camera's own animated motion, with a (slower) speed of light"),
        ),
        default="WORLD",
    )
    velocity: FloatVectorProperty(
        name="β", description="World-frame velocity over the speed of light (keyframeable)",
        size=3, subtype="XYZ", default=(0.0, 0.0, 0.0), min=-LIMIT, max=LIMIT, step=1,
        precision=4, update=_sync,
    )
    speed: FloatProperty(
        name="Speed β", description="Speed over c along the camera's view (negative: backward)",
        default=0.0, min=-LIMIT, max=LIMIT, step=1, precision=4, update=_sync,
    )
    light_speed: FloatProperty(
        name="Speed of Light", description="c in scene units per second (Camera Motion mode)",
        default=10.0, min=1e-6, soft_max=1e4, unit="VELOCITY",
    )
    effects: EnumProperty(
        name="Effects",
        items=(
            ("geometry", "Geometry", "Aberration of light only"),
            ("doppler", "+ Doppler", "Aberration and the Doppler shift of colour"),
            ("all", "+ Searchlight", "Aberration, Doppler shift and the searchlight effect"),
        ),
        default="all",
    )
    exposure: FloatProperty(name="Exposure", description="Exposure in stops", default=0.0,
                            min=EXPOSURE_MIN, max=EXPOSURE_MAX, soft_min=-20, soft_max=20,
                            update=_sync)
    default_temperature: FloatProperty(
        name="Default Temperature",
        description="Planck temperature of the basis for content without a temperature "
                    "(RGB emission, HDRIs, textures)",
        default=6504.0, min=1000.0, max=40000.0, subtype="TEMPERATURE",
    )
    rgb_model: EnumProperty(
        name="RGB Colour",
        description="Doppler colour of content without a temperature (textures, HDRIs, RGB "
                    "emission)",
        items=(("spectral", "Spectral", "A smooth reflectance spectrum per RGB (Jakob & "
                                        "Hanika 2019), shifted exactly: hues change with "
                                        "speed (needs the default temperature 6504 K)"),
               ("tint", "Tint", "The illuminant's colour shifts, the surface's hue never "
                                "does")),
        default=rgb_model.DEFAULT_MODEL,
    )
    # Explicit numbers: files saved before "auto" existed keep their stored choice.
    method: EnumProperty(
        name="Method",
        items=(("auto", "Automatic", "The cheapest exact path for the shot: Direct with Cycles, "
                                     "unless one radiance map can serve many frames (a camera "
                                     "at rest); a radiance map with Eevee", "", 2),
               ("cubemap", "Radiance Map", "Six cube faces and a compositor lens (any engine)",
                "", 0),
               ("direct", "Direct (Cycles)", "Exact: an aberrating OSL camera in Cycles", "",
                1)),
        default="auto",
    )
    capture: EnumProperty(
        name="Capture",
        items=(("auto", "Automatic", "Chosen per shot: one full map where it serves every "
                                     "frame (a camera at rest), else adaptive with Cycles and "
                                     "full with Eevee"),
               ("adaptive", "Adaptive", "Only the region and resolution the view needs (a map "
                                        "for each frame's β and view)"),
               ("full", "Full", "Six full cube faces at Face Size (the seed's method; one map "
                                "serves every velocity, one face size for the whole range)")),
        default="auto",
    )
    face_size: IntProperty(name="Face Size", description="Cube-face size in pixels (0: automatic)",
                           default=0, min=0, soft_max=4096)
    samples: IntProperty(name="Samples", description="Capture samples (0: the scene's own)",
                         default=0, min=0)
    interpolation: EnumProperty(
        name="Interpolation",
        items=(("Bicubic", "Bicubic", "Smoothest; the most accurate in the benchmark"),
               ("Bilinear", "Bilinear", "The seed's lookup"),
               ("Anisotropic", "Anisotropic", "Can smear the ±180° seam of small maps")),
        default="Bicubic",
    )
    show_overlay: BoolProperty(name="Overlay", default=False,
                               description="Print β, γ and the frame time on rendered frames")
    motion_velocity: FloatVectorProperty(
        name="Baked Motion β",
        description="β of the camera's own motion, keyframed on every frame of the scene range "
                    "by Set Up Relativistic Compositor in Camera Motion mode; it drives the "
                    "compositor (set-up overwrites it: do not edit)",
        size=3, subtype="XYZ", default=(0.0, 0.0, 0.0), min=-LIMIT, max=LIMIT, precision=4,
        update=_sync,
    )
    live: BoolProperty(
        name="Live",
        description="Live preview: re-capture the radiance map at preview resolution whenever "
                    "the frame changes or the camera moves, face by face in the background, "
                    "and show it in the viewport compositor (turning it off restores the scene)",
        default=False, options=set(),
        update=_live_changed,
    )
    live_face_size: IntProperty(
        name="Preview Face Size",
        description="Cube-face size of the live preview's maps (0: matched to the preview's "
                    "size)", default=0, min=0, soft_max=1024, options=set())
    live_samples: IntProperty(
        name="Preview Samples", description="Render samples of the live preview's maps",
        default=4, min=1, soft_max=64, options=set())


CLASSES = (StarbowCameraSettings,)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Object.starbow = PointerProperty(type=StarbowCameraSettings)


def unregister():
    del bpy.types.Object.starbow
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)


#: The settings whose keys or drivers make an object's velocity "keyed" (the limit rule of
#: :func:`..core.velocity.settle`).
VELOCITY_PATHS = ("starbow.velocity", "starbow.speed")


def velocity_animated(ob):
    """Whether ``ob``'s Starbow velocity is keyed or animated: its velocity or speed has
    F-curves or drivers, or the mode is *Camera Motion* (``MOTION``).  Over the limit such a
    velocity is limited with a warning; one set directly is refused
    (:func:`..core.velocity.settle`)."""
    s = ob.starbow
    if s.velocity_mode == "MOTION":
        return True
    ad = ob.animation_data
    if ad is None:
        return False
    if any(d.data_path in VELOCITY_PATHS for d in ad.drivers):
        return True
    if ad.action is None or ad.action_slot is None:
        return False
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot)
    return bag is not None and any(fc.data_path in VELOCITY_PATHS for fc in bag.fcurves)


def evaluate_velocity(scene, cam, frame=None, *, differentiate=True, light_speed=None):
    """The world-frame β of ``cam`` at ``frame`` (default: the current frame), under the limit
    rule (:func:`..core.velocity.settle`: refused above the limit when set directly, limited
    with a warning when keyed, :func:`velocity_animated`).

    ``MOTION`` differentiates the camera's world position over ±half a frame (which changes
    the scene's frame and back); with ``differentiate=False`` (inside a panel's draw, where
    changing frames is not allowed) it reports the baked ``motion_velocity`` instead.  Any
    object's Starbow velocity is evaluated the same way; ``light_speed`` (scene units per
    second) replaces its own *Speed of Light* (a moving object's *Object Motion* uses the
    scene camera's).

    Raises
    ------
    StarbowError
        A velocity set directly above the limit, NaN components, a bad speed of light.
    """
    s = cam.starbow
    if frame is not None and frame != scene.frame_current:
        scene.frame_set(frame)
    view = -cam.matrix_world.to_3x3().col[2]
    cam_v = (0.0, 0.0, 0.0)
    if s.velocity_mode == "MOTION" and not differentiate:
        return vel.evaluate("WORLD", velocity=tuple(s.motion_velocity), name=cam.name,
                            animated=True)
    if s.velocity_mode == "MOTION":
        f = scene.frame_current
        fps = scene.render.fps / scene.render.fps_base
        scene.frame_set(f - 1, subframe=0.5)
        p0 = cam.matrix_world.translation.copy()
        scene.frame_set(f, subframe=0.5)
        p1 = cam.matrix_world.translation.copy()
        scene.frame_set(f)
        cam_v = tuple((p1 - p0) * fps)
    return vel.evaluate(s.velocity_mode, velocity=tuple(s.velocity), speed=s.speed,
                        view_direction=tuple(view), camera_velocity=cam_v,
                        light_speed=s.light_speed if light_speed is None else light_speed,
                        name=cam.name, animated=velocity_animated(cam))
