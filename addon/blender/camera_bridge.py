# SPDX-License-Identifier: GPL-3.0-or-later
"""Read a Blender camera into the pure :class:`~starbow.addon.core.camera.CameraModel`."""

from __future__ import annotations

import numpy as np

from ..core.camera import CameraModel
from ..core.errors import StarbowError


def render_size(scene):
    """The output resolution in pixels (resolution × percentage), as Blender computes it."""
    r = scene.render
    pct = r.resolution_percentage / 100.0
    return max(1, int(r.resolution_x * pct)), max(1, int(r.resolution_y * pct))


def camera_object(scene):
    cam = scene.camera
    if cam is None:
        raise StarbowError(f"scene {scene.name!r} has no camera: add one and make it active")
    if cam.type != "CAMERA":
        raise StarbowError(f"the scene's camera {cam.name!r} is not a camera object")
    return cam


def camera_model(scene, cam=None):
    """A :class:`CameraModel` of the scene's camera at the current frame.

    Raises
    ------
    StarbowError
        No camera, or a projection Starbow does not support (orthographic, fisheye, custom).
    """
    cam = cam or camera_object(scene)
    data = cam.data
    w, h = render_size(scene)
    rot = np.array(cam.matrix_world.to_3x3().normalized(), dtype=np.float64)
    common = dict(width=w, height=h, rotation=rot,
                  pixel_aspect_x=scene.render.pixel_aspect_x,
                  pixel_aspect_y=scene.render.pixel_aspect_y)
    if data.type == "PERSP":
        return CameraModel(projection="PERSP", lens=data.lens, sensor_width=data.sensor_width,
                           sensor_height=data.sensor_height, sensor_fit=data.sensor_fit,
                           shift_x=data.shift_x, shift_y=data.shift_y, **common)
    if data.type == "PANO" and data.panorama_type == "EQUIRECTANGULAR":
        return CameraModel(projection="EQUIRECT", **common)
    if data.type == "PANO":
        kind = f"a {data.panorama_type.lower().replace('_', ' ')} panorama"
    else:
        kind = {"ORTHO": "orthographic", "CUSTOM": "a custom (OSL) camera"}.get(
            data.type, data.type.lower())
    raise StarbowError(
        f"camera {cam.name!r} is {kind}: Starbow renders perspective and "
        "equirectangular panoramic cameras")


def camera_position(cam):
    """The camera's world position (the observer's position)."""
    return np.array(cam.matrix_world.translation, dtype=np.float64)
