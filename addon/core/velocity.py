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

The one limit rule (:func:`settle`), for the camera, the command line's ``--velocity`` and
moving objects alike: ``|β| ≤ BETA_LIMIT`` (0.9999, γ ≈ 70.7, where the Doppler–searchlight
table ends).

* A velocity **set directly** (a number typed in, ``--velocity``) above the limit is refused:
  ``'Camera': |velocity| = 1.273 is above the limit 0.9999``.  Nothing is changed silently.
* A velocity that is **keyed or animated** (its property has F-curves or drivers, or the mode
  is ``MOTION``) may overshoot between keys (a Bézier handle) or come from a camera moving
  faster than ``light_speed``: it is limited radially to ``BETA_LIMIT`` at that frame, with the
  warning ``'Camera': the keyed velocity reaches c; limited to |β| = 0.9999``, never passed on
  as ``|β| ≥ 1``.

``speed`` and each component of ``velocity`` also have hard limits ``±BETA_LIMIT`` in Blender
(which clamps animated values to them); the vector can still be longer.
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
    """An evaluated velocity: ``beta`` (world frame), ``gamma``, whether it was limited and, if
    so, the ``warning`` that says so (:func:`settle`)."""

    beta: tuple
    gamma: float
    limited: bool
    warning: str | None = None

    @property
    def speed(self):
        return math.sqrt(sum(b * b for b in self.beta))


def speed_text(speed):
    """``|β|`` as the limit messages show it: four significant digits, more where fewer would
    put it on the other side of :data:`BETA_LIMIT` or of 1.

    >>> speed_text(1.1313708498984762), speed_text(0.99995), speed_text(0.99990001)
    ('1.131', '0.99995', '0.99990001')
    """
    if not math.isfinite(speed):
        return str(speed)
    for digits in range(4, 18):
        text = f"{speed:.{digits}g}"
        shown = float(text)
        if (shown > BETA_LIMIT) == (speed > BETA_LIMIT) and (shown >= 1) == (speed >= 1):
            return text
    return repr(speed)


def above_limit(speed, name=None):
    """The one message of a velocity set above the limit (``name``: whose, quoted).

    >>> above_limit(1.1313708498984762, "Camera")
    "'Camera': |velocity| = 1.131 is above the limit 0.9999"
    >>> above_limit(0.99995)
    '|velocity| = 0.99995 is above the limit 0.9999'
    """
    who = f"{name!r}: " if name is not None else ""
    return f"{who}|velocity| = {speed_text(speed)} is above the limit {BETA_LIMIT}"


def keyed_limit_warning(name=None):
    """The one warning of a keyed (animated) velocity limited to :data:`BETA_LIMIT`.

    >>> keyed_limit_warning("Camera")
    "'Camera': the keyed velocity reaches c; limited to |β| = 0.9999"
    """
    who = f"{name!r}: " if name is not None else ""
    return f"{who}the keyed velocity reaches c; limited to |β| = {BETA_LIMIT}"


def norm(beta):
    """``|beta|`` without overflow for huge finite components (``inf`` stays ``inf``).

    >>> norm([3.0, 4.0, 0.0]), norm([1e308, 1e308, 0.0])
    (5.0, 1.4142135623730951e+308)
    """
    return math.hypot(*(float(x) for x in np.asarray(beta, dtype=np.float64).reshape(-1)))


def settle(beta, *, name=None, animated=False):
    """The one limit rule (module docstring): ``beta`` as a :class:`Velocity`.

    Parameters
    ----------
    beta : sequence of 3 float
        The world-frame β as set or evaluated.
    name : str, optional
        Whose velocity it is (an object's name), for the messages.
    animated : bool
        Keyed or driven (or the ``MOTION`` mode): over the limit it is limited, with
        :func:`keyed_limit_warning`; else it is refused.

    Raises
    ------
    StarbowError
        NaN or infinite components; ``|beta| > BETA_LIMIT`` when not ``animated``
        (:func:`above_limit`).

    Examples
    --------
    >>> settle((0.0, 0.6, 0.0))
    Velocity(beta=(0.0, 0.6, 0.0), gamma=1.25, limited=False, warning=None)
    >>> settle((0.0, 0.0, 2.0), name="Camera", animated=True).warning
    "'Camera': the keyed velocity reaches c; limited to |β| = 0.9999"
    >>> settle((0.8, 0.8, 0.0), name="Camera")
    Traceback (most recent call last):
    ...
    starbow.addon.core.errors.StarbowError: 'Camera': |velocity| = 1.131 is above the limit 0.9999
    """
    b = np.asarray(beta, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(b)):
        who = f"{name!r}: " if name is not None else ""
        raise StarbowError(f"{who}velocity has NaN or infinite components: {b.tolist()}")
    s = norm(b)
    warning = None
    if s > BETA_LIMIT:
        if not animated:
            raise StarbowError(above_limit(s, name))
        b, s, warning = b * (BETA_LIMIT / s), BETA_LIMIT, keyed_limit_warning(name)
    return Velocity(tuple((b + 0.0).tolist()), 1.0 / math.sqrt((1 - s) * (1 + s)),
                    warning is not None, warning)


def evaluate(mode, *, velocity=(0, 0, 0), speed=0.0, view_direction=(0, 0, -1),
             camera_velocity=(0, 0, 0), light_speed=1.0, name=None, animated=False):
    """The world-frame β of one frame from the settings of one mode (module docstring),
    under the limit rule of :func:`settle` (``MOTION`` counts as animated).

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
    name : str, optional
        Whose velocity: every message starts with it, quoted (``'Cube': …``).
    animated : bool
        The setting is keyed or driven (see :func:`settle`).

    Returns
    -------
    Velocity
    """
    who = f"{name!r}: " if name is not None else ""  # every message names whose it is
    if mode == "WORLD":
        raw = np.asarray(velocity, dtype=np.float64)
    elif mode == "VIEW":
        v = np.asarray(view_direction, dtype=np.float64)
        n = float(np.linalg.norm(v))
        if not math.isfinite(n) or n == 0:
            raise StarbowError(f"{who}the view direction is undefined")
        raw = v / n * float(speed)
    elif mode == "MOTION":
        if not (light_speed > 0 and math.isfinite(light_speed)):
            raise StarbowError(f"{who}the speed of light must be positive, got {light_speed!r}")
        raw = np.asarray(camera_velocity, dtype=np.float64) / float(light_speed)
    else:
        raise StarbowError(f"{who}unknown velocity mode {mode!r}; use one of "
                           f"{', '.join(MODES)}")
    return settle(raw, name=name, animated=animated or mode == "MOTION")
