# SPDX-License-Identifier: GPL-3.0-or-later
"""The observer's velocity from the camera's Starbow settings (pure; no bpy).

Three ways to give the velocity, all keyframeable in Blender:

``WORLD``
    ``velocity``: the world-frame β vector itself.
``VIEW``
    ``speed``: β along the camera's view direction (negative: moving backward).
``MOTION``
    β = (the camera's own world-space velocity in scene units per second) / ``light_speed``
    (a "slower speed of light" in scene units per second).

No interpolation may carry the speed to c.  ``speed`` and each component of ``velocity`` have
hard limits ``±BETA_LIMIT`` (Blender clamps animated values to them), and the vector that comes
out is limited radially to ``|β| ≤ BETA_LIMIT``: a Bézier overshoot between keys, or a camera
moving faster than ``light_speed``, is limited there and reported (``limited = True``), never
passed on as ``|β| ≥ 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import StarbowError

#: The largest speed a camera setting can reach (γ ≈ 70.7).
BETA_LIMIT = 0.9999

MODES = ("WORLD", "VIEW", "MOTION")


@dataclass(frozen=True)
class Velocity:
    """An evaluated observer velocity: ``beta`` (world frame), ``gamma``, and whether it was limited."""

    beta: tuple
    gamma: float
    limited: bool

    @property
    def speed(self):
        return math.sqrt(sum(b * b for b in self.beta))


def limit(beta, beta_max=BETA_LIMIT):
    """Scale ``beta`` radially to ``|beta| <= beta_max``; return ``(beta, limited)``.

    Raises
    ------
    StarbowError
        NaN or infinite components.

    Examples
    --------
    >>> b, limited = limit([0.0, 0.0, 2.0])
    >>> b.tolist(), limited
    ([0.0, 0.0, 0.9999], True)
    >>> evaluate("VIEW", speed=0.6, view_direction=(0, 1, 0))
    Velocity(beta=(0.0, 0.6, 0.0), gamma=1.25, limited=False)
    """
    b = np.asarray(beta, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(b)):
        raise StarbowError(f"velocity has NaN or infinite components: {b.tolist()}")
    s = float(np.linalg.norm(b))
    if s > beta_max:
        return b * (beta_max / s), True
    return b, False


def evaluate(mode, *, velocity=(0, 0, 0), speed=0.0, view_direction=(0, 0, -1),
             camera_velocity=(0, 0, 0), light_speed=1.0):
    """The world-frame β of one frame from the settings of one mode (module docstring).

    Parameters
    ----------
    mode : {'WORLD', 'VIEW', 'MOTION'}
    velocity : sequence of float
        β vector (``WORLD``).
    speed : float
        β along the view (``VIEW``).
    view_direction : sequence of float
        The camera's world view direction (``VIEW``).
    camera_velocity : sequence of float
        The camera's world velocity in scene units per second (``MOTION``).
    light_speed : float
        c in scene units per second (``MOTION``), > 0.

    Returns
    -------
    Velocity
    """
    if mode == "WORLD":
        raw = np.asarray(velocity, dtype=np.float64)
    elif mode == "VIEW":
        v = np.asarray(view_direction, dtype=np.float64)
        n = float(np.linalg.norm(v))
        if not math.isfinite(n) or n == 0:
            raise StarbowError("the camera's view direction is undefined")
        raw = v / n * float(speed)
    elif mode == "MOTION":
        if not (light_speed > 0 and math.isfinite(light_speed)):
            raise StarbowError(f"the speed of light must be positive, got {light_speed!r}")
        raw = np.asarray(camera_velocity, dtype=np.float64) / float(light_speed)
    else:
        raise StarbowError(f"unknown velocity mode {mode!r}; use one of {', '.join(MODES)}")
    b, limited = limit(raw)
    s = float(np.linalg.norm(b))
    return Velocity(tuple(b.tolist()), 1.0 / math.sqrt((1 - s) * (1 + s)), limited)
