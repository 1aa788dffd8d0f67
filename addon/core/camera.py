# SPDX-License-Identifier: GPL-3.0-or-later
"""The output camera: pixel → viewing direction, following Blender's camera model.

A :class:`CameraModel` holds what Starbow needs of a Blender camera with no bpy in sight, so the
numpy reference, the tests and the compositor node group share one definition.

Perspective (Blender's ``BKE_camera_params_compute_viewplane``): the sensor fit picks the image
dimension the sensor size spans (``AUTO``: the larger one, with ``sensor_width``); shifts are in
units of that dimension.  For a pixel centre ``(px + 1/2, py + 1/2)`` counted from the bottom-left,
in camera space (+X right, +Y up, looking along -Z):

``x = (px + 1/2 - W/2 + shift_x * F) * s``,  ``y = ((py + 1/2 - H/2) * a + shift_y * F) * s``,
``z = -1``, with ``F`` the fitted dimension in (aspect-corrected) pixels, ``s = sensor / (F f)``
and ``a = pixel_aspect_y / pixel_aspect_x``.

Equirectangular (360° output, for VR video): the camera's view direction (-Z) is at the image
centre and its +Y at the top, with the same ``u``, ``v`` mapping as :mod:`.sphere` applied in
camera coordinates (forward ↦ +X, left ↦ +Y, up ↦ +Z).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import sphere

__all__ = ["CameraModel"]


@dataclass(frozen=True)
class CameraModel:
    """A camera: resolution, projection and world orientation.

    Parameters
    ----------
    width, height : int
        Output resolution in pixels (after Blender's resolution percentage).
    projection : {'PERSP', 'EQUIRECT'}
    lens : float
        Focal length in mm (perspective).
    sensor_width, sensor_height : float
        Sensor size in mm.
    sensor_fit : {'AUTO', 'HORIZONTAL', 'VERTICAL'}
    shift_x, shift_y : float
        Lens shift in units of the fitted dimension.
    pixel_aspect_x, pixel_aspect_y : float
    rotation : numpy.ndarray
        3×3 world rotation of the camera (columns: camera +X, +Y, +Z in world coordinates).
    """

    width: int
    height: int
    projection: str = "PERSP"
    lens: float = 50.0
    sensor_width: float = 36.0
    sensor_height: float = 24.0
    sensor_fit: str = "AUTO"
    shift_x: float = 0.0
    shift_y: float = 0.0
    pixel_aspect_x: float = 1.0
    pixel_aspect_y: float = 1.0
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"camera resolution must be positive, got {self.width}×{self.height}")
        if self.projection not in ("PERSP", "EQUIRECT"):
            raise ValueError(
                f"unsupported camera projection {self.projection!r}: Starbow supports perspective "
                "and equirectangular (360°) cameras"
            )
        if self.projection == "PERSP" and not (self.lens > 0 and self.sensor_width > 0
                                               and self.sensor_height > 0):
            raise ValueError("focal length and sensor size must be positive")
        if self.sensor_fit not in ("AUTO", "HORIZONTAL", "VERTICAL"):
            raise ValueError(f"unknown sensor fit {self.sensor_fit!r}")
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise ValueError("camera rotation must be a finite 3×3 matrix")
        object.__setattr__(self, "rotation", r)

    # -- perspective -------------------------------------------------------------------------
    def plane_params(self):
        """Return ``(scale_x, scale_y, offset_x, offset_y)`` of the image plane at z = -1.

        ``x_cam = (px + 1/2) * scale_x + offset_x`` and likewise for y, with ``px``, ``py``
        pixel indices from the bottom-left.  The compositor node group evaluates exactly this.
        """
        w, h = float(self.width), float(self.height)
        a = self.pixel_aspect_y / self.pixel_aspect_x
        fit = self.sensor_fit
        if fit == "AUTO":
            fit = "HORIZONTAL" if w >= h * a else "VERTICAL"
            sensor = self.sensor_width
        elif fit == "HORIZONTAL":
            sensor = self.sensor_width
        else:
            sensor = self.sensor_height
        f_dim = w if fit == "HORIZONTAL" else h * a
        s = sensor / (f_dim * self.lens)
        return (s, s * a, (-w / 2 + self.shift_x * f_dim) * s,
                (-h / 2 * a + self.shift_y * f_dim) * s)

    def camera_directions(self):
        """Unit viewing directions in camera space, shape ``(H, W, 3)``, **top row first**."""
        w, h = self.width, self.height
        if self.projection == "EQUIRECT":
            d = sphere.equirect_directions(w, h)  # pano frame: +X forward, +Y left, +Z up
            return np.stack([-d[..., 1], d[..., 2], -d[..., 0]], axis=-1)
        sx, sy, ox, oy = self.plane_params()
        px = (np.arange(w) + 0.5) * sx + ox
        py = (np.arange(h)[::-1] + 0.5) * sy + oy
        xx, yy = np.meshgrid(px, py)
        d = np.stack([xx, yy, -np.ones_like(xx)], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def world_directions(self):
        """Unit viewing directions in world axes (the observer frame), ``(H, W, 3)``, top first."""
        return self.camera_directions() @ self.rotation.T

    @property
    def view_direction(self):
        """The camera's optical axis (-Z) in world coordinates."""
        return -self.rotation[:, 2]
