# SPDX-License-Identifier: GPL-3.0-or-later
"""Objects that move: where the camera sees them, their shape, and their light's shift (pure).

Conventions (docs/physics.md, "Objects that move"):

* ``beta_e``: an object's velocity over c in world coordinates (the scene's frame S), a 3-vector,
  ``|beta_e| < 1``; ``gamma_e = 1/sqrt(1 - |beta_e|^2)``.  Units have c = 1: lengths are scene
  units and times are the light's path length in scene units, so no value of c is needed.
* The object's location and rotation at a frame are its state at that frame's time ``t0`` in S;
  its mesh is its *rest* shape.  ``x_c`` is the camera's position at ``t0``.

What the camera at ``(x_c, t0)`` sees of a point of a uniformly moving object:

1. **Contraction** about the object's origin ``o`` (the rest shape seen in S at one time):
   ``x' = o + (x - o) - (1 - 1/gamma_e) ((x - o).u) u``, ``u = beta_e/|beta_e|``.
2. **Light-travel time**: the point moves as ``x'(t) = x' + beta_e (t - t0)``; its light that
   reaches ``x_c`` at ``t0`` left at ``t_r`` with ``|x'(t_r) - x_c| = t0 - t_r``.  With
   ``a = x' - x_c`` and ``tau = t0 - t_r`` (the light's path length):
   ``(1 - beta_e^2) tau^2 + 2 (a.beta_e) tau - a^2 = 0``,

   ``tau = [-a.beta_e + sqrt((a.beta_e)^2 + (1 - beta_e^2) a^2)] / (1 - beta_e^2)``
   ``    = a^2 / [a.beta_e + sqrt((a.beta_e)^2 + (1 - beta_e^2) a^2)]``,

   and the point is seen at ``x_c + a - beta_e tau``.  (The second form has no cancellation when
   ``a.beta_e >= 0``, the first none when ``a.beta_e <= 0``; each is used where it is exact.)
3. **The emitter's Doppler factor** in the seed's convention ``lambda_seen = D lambda_emitted``:
   ``D_e = gamma_e (1 - beta_e.k)``, ``k`` the unit photon direction toward the camera in S
   (``k = (beta_e tau - a)/tau``: ``|a - beta_e tau| = tau`` by construction).  A blackbody at
   rest temperature ``T`` is a blackbody at ``T/D_e`` in S, brightness included (``I_nu/nu^3``
   is invariant).  Along one ray the observer's own factor ``D_obs`` and ``D_e`` multiply:
   ``D = D_obs D_e``.

So ``beta_e = 0`` is exactly the identity (``x' = x``, seen at ``x``, ``D_e = 1``).  At
``beta_e = 0.8`` an object 6 units abeam is seen 8 units behind where it is "now"
(:func:`seen_positions`).

Flat faces between mapped vertices are only a first-order image of the exact, curved one:
:func:`refinement_level` chooses the uniform subdivision that brings the chord error of a
mesh's edges below a tolerance in output pixels.

References
----------
.. [1] J. Terrell, "Invisibility of the Lorentz contraction", Phys. Rev. 116, 1041 (1959).
.. [2] R. Penrose, "The apparent shape of a relativistically moving sphere", Proc. Camb. Phil.
   Soc. 55, 137 (1959).
.. [3] D. Weiskopf, "Fast Visualization of Special Relativistic Effects on Geometry and
   Illumination", Proc. EG/IEEE TCVG Symposium on Visualization (2000): eq. (3), the
   searchlight law used for both factors.
"""

from __future__ import annotations

import math

import numpy as np

from . import optics
from .errors import StarbowError
from .velocity import BETA_LIMIT

__all__ = [
    "check_object_velocity",
    "gamma",
    "contract",
    "light_path_length",
    "seen_positions",
    "photon_directions",
    "emitter_doppler",
    "log_emitter_doppler",
    "chord_error",
    "refinement_level",
    "lut_reach",
    "view_pixel_angle",
    "MAX_LEVEL",
]

#: The deepest uniform subdivision :func:`refinement_level` asks for (each level: 4× the faces).
MAX_LEVEL = 6


def check_object_velocity(beta, name="object"):
    """Return ``beta`` as a float64 3-vector, or raise :class:`StarbowError` (one line).

    The same rule as the camera's: finite components and ``|beta| <= BETA_LIMIT`` (0.9999).

    Examples
    --------
    >>> check_object_velocity((0.0, 0.6, 0.0)).tolist()
    [0.0, 0.6, 0.0]
    >>> check_object_velocity((0.8, 0.8, 0.0), "Cube")
    Traceback (most recent call last):
    ...
    starbow.addon.core.errors.StarbowError: 'Cube': |velocity| = 1.131 is above the limit 0.9999
    """
    b = np.asarray(beta, dtype=np.float64)
    if b.shape != (3,):
        raise StarbowError(f"{name!r}: velocity must be 3 numbers, got {np.shape(beta)}")
    if not np.all(np.isfinite(b)):
        raise StarbowError(f"{name!r}: velocity has NaN or infinite components: {b.tolist()}")
    s = float(np.linalg.norm(b))
    if s > BETA_LIMIT:
        raise StarbowError(f"{name!r}: |velocity| = {s:.4g} is above the limit {BETA_LIMIT}")
    return b


def _speed(beta):
    return float(np.linalg.norm(np.asarray(beta, dtype=np.float64)))


def gamma(beta):
    """``1/sqrt((1 - |beta|)(1 + |beta|))`` (no cancellation near 1).

    >>> round(gamma((0.0, 0.8, 0.0)), 12)
    1.666666666667
    """
    s = _speed(beta)
    return 1.0 / math.sqrt((1.0 - s) * (1.0 + s))


def contract(points, origin, beta):
    """The rest shape ``points`` (world coordinates at ``t0``) contracted by ``1/gamma`` along
    ``beta`` about ``origin`` (step 1 of the module docstring).

    Parameters
    ----------
    points : array_like, shape (..., 3)
    origin : array_like, shape (3,)
    beta : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (..., 3), float64

    Examples
    --------
    >>> contract([[2.0, 1.0, 0.0]], [0, 0, 0], [0.6, 0, 0]).tolist()
    [[1.6, 1.0, 0.0]]
    """
    p = np.asarray(points, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    s = _speed(b)
    if s == 0.0:
        return p.copy()
    u = b / s
    shrink = s * s / (1.0 + math.sqrt((1.0 - s) * (1.0 + s)))  # 1 - 1/gamma, no cancellation
    rel = p - o
    return p - shrink * (rel @ u)[..., None] * u


def light_path_length(a, beta):
    """``tau``: the path length of the light that reaches the camera now from a point now at
    offset ``a`` from it, the point moving with ``beta`` (step 2 of the module docstring).

    Parameters
    ----------
    a : array_like, shape (..., 3)
        Point − camera, at the frame's time (after contraction).
    beta : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (...), float64, ``tau >= 0`` (0 exactly where ``a = 0``).

    Examples
    --------
    An object 6 units abeam at β = 0.8 is seen where it was 10 units of light-time ago:

    >>> round(float(light_path_length([0.0, 6.0, 0.0], [0.8, 0.0, 0.0])), 12)
    10.0
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    s = _speed(b)
    a2 = np.einsum("...i,...i->...", a, a)
    ab = a @ b
    k = (1.0 - s) * (1.0 + s)
    root = np.sqrt(ab * ab + k * a2)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau_pos = a2 / (ab + root)           # exact for a.beta >= 0
        tau_neg = (root - ab) / k            # exact for a.beta <= 0
    tau = np.where(ab >= 0, tau_pos, tau_neg)
    return np.where(a2 > 0, tau, 0.0)


def seen_positions(points, origin, beta, observer):
    """Where the camera at ``observer`` sees the rest-shape ``points`` of an object with origin
    ``origin`` moving with ``beta``: contracted, then at the light's emission time.

    Returns
    -------
    ndarray, shape (..., 3): world positions (``points`` exactly where ``beta = 0``).

    Examples
    --------
    >>> seen_positions([[0.0, 6.0, 0.0]], [0, 6, 0], [0.8, 0, 0], [0, 0, 0]).round(12).tolist()
    [[-8.0, 6.0, 0.0]]
    """
    b = np.asarray(beta, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if _speed(b) == 0.0:
        return p.copy()
    x_c = np.asarray(observer, dtype=np.float64)
    a = contract(p, origin, b) - x_c
    tau = light_path_length(a, b)
    return x_c + a - tau[..., None] * b


def photon_directions(seen, observer):
    """Unit photon directions ``k`` from ``seen`` points toward the camera at ``observer``."""
    v = np.asarray(observer, dtype=np.float64) - np.asarray(seen, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def emitter_doppler(beta, k):
    """``D_e = gamma_e (1 - beta_e.k)`` for photon directions ``k`` toward the camera (step 3).

    ``1 - beta.k`` is formed as ``(1 - |beta|) + |beta| |u - k|^2 / 2`` (``u = beta/|beta|``),
    without cancellation where the photon runs along the motion.

    Parameters
    ----------
    beta : array_like, shape (3,)
    k : array_like, shape (..., 3), unit vectors

    Returns
    -------
    ndarray, shape (...)

    Examples
    --------
    Light emitted straight ahead of the motion is blueshifted (D_e < 1), light seen at 90° in S
    shows the transverse shift D_e = gamma_e:

    >>> b = [0.6, 0.0, 0.0]
    >>> [round(float(x), 12) for x in emitter_doppler(b, [[1, 0, 0], [0, 1, 0], [-1, 0, 0]])]
    [0.5, 1.25, 2.0]
    """
    b = np.asarray(beta, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    s = _speed(b)
    if s == 0.0:
        return np.ones(k.shape[:-1])
    u = b / s
    d = u - k
    one_minus = (1.0 - s) + s * 0.5 * np.einsum("...i,...i->...", d, d)
    return gamma(b) * one_minus


def log_emitter_doppler(beta, k):
    """``ln D_e`` (:func:`emitter_doppler`): what the capture stores per pixel."""
    return np.log(emitter_doppler(beta, k))


def _angle(u, v):
    """Angle between the vectors of ``u`` and ``v`` (``(..., 3)``), accurate when small."""
    un = u / np.linalg.norm(u, axis=-1, keepdims=True)
    vn = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return 2.0 * np.arctan2(np.linalg.norm(un - vn, axis=-1), np.linalg.norm(un + vn, axis=-1))


def chord_error(points, edges, origin, beta, observer):
    """The largest angle (radians, seen from ``observer``) between the exact image of an edge's
    midpoint and the midpoint of its mapped ends: how far a flat face strays from the curved
    image that :func:`seen_positions` maps it to.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Rest-shape vertex positions (world, at ``t0``).
    edges : array_like of int, shape (m, 2)
        Vertex index pairs.

    Returns
    -------
    float
        0 where ``beta = 0`` or there are no edges.
    """
    p = np.asarray(points, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(e) == 0 or _speed(beta) == 0.0:
        return 0.0
    x_c = np.asarray(observer, dtype=np.float64)
    ends = seen_positions(p, origin, beta, observer)
    mid = seen_positions(0.5 * (p[e[:, 0]] + p[e[:, 1]]), origin, beta, observer)
    chord = 0.5 * (ends[e[:, 0]] + ends[e[:, 1]])
    return float(np.max(_angle(mid - x_c, chord - x_c)))


def refinement_level(points, edges, origin, beta, observer, pixel_angle, tolerance=0.25,
                     max_level=MAX_LEVEL):
    """The uniform subdivision level that keeps a mesh's flat faces within ``tolerance`` output
    pixels of its exact (curved) image.

    Each level halves every edge; the chord error of a smooth map falls four-fold per halving
    (it is second order in the edge length), so the level is
    ``ceil(log4(error / (tolerance * pixel_angle)))``, at least 0, at most ``max_level``.

    Parameters
    ----------
    points, edges, origin, beta, observer
        As :func:`chord_error`.
    pixel_angle : float
        Angle one output pixel spans at the view's centre (radians), > 0.
    tolerance : float
        Allowed error in output pixels.
    max_level : int

    Returns
    -------
    tuple
        ``(level, error_px)``: the level and the error in pixels expected at it (the measured
        chord error at level 0 over ``4**level``).

    Examples
    --------
    A 2-unit square 6 units abeam passing at β = 0.9, seen at 1 mrad per pixel:

    >>> pts = [[-1, 6, -1], [1, 6, -1], [1, 6, 1], [-1, 6, 1]]
    >>> level, err = refinement_level(pts, [[0, 1], [1, 2], [2, 3], [3, 0]], [0, 6, 0],
    ...                               [0.9, 0, 0], [0, 0, 0], 1e-3)
    >>> level, round(err, 3)
    (3, 0.11)
    """
    if not pixel_angle > 0:
        raise ValueError(f"pixel_angle must be positive, got {pixel_angle!r}")
    err0 = chord_error(points, edges, origin, beta, observer) / float(pixel_angle)
    if err0 <= tolerance:
        return 0, err0
    level = min(int(max_level), max(0, math.ceil(math.log(err0 / tolerance, 4.0))))
    return level, err0 / 4.0 ** level


def lut_reach(object_speed, observer_limit=BETA_LIMIT, base_size=2049):
    """``(beta_max, size)`` of a Doppler LUT that covers ``D = D_obs D_e`` when objects move
    with speeds up to ``object_speed``, at the node density of the usual table.

    The two factors multiply, so their logarithms add: the range ``|ln D| <= artanh(β_obs) +
    artanh(β_e)`` (rapidities add) is that of one boost at ``tanh`` of the sum.  The size keeps
    the usual table's nodes per unit of ln D (``base_size`` over the observer's range; odd, so
    that D = 1 stays a node).

    Examples
    --------
    >>> lut_reach(0.0)
    (0.9999, 2049)
    >>> beta, size = lut_reach(0.9)
    >>> round(beta, 8), size
    (0.99999474, 2659)
    """
    s = float(object_speed)
    if not 0.0 <= s <= BETA_LIMIT:
        raise ValueError(f"object speed must be in [0, {BETA_LIMIT}], got {object_speed!r}")
    if s == 0.0:
        return float(observer_limit), int(base_size)
    base = math.atanh(observer_limit)
    reach = base + math.atanh(s)
    size = 2 * math.ceil((base_size - 1) / 2 * reach / base) + 1
    return math.tanh(reach), int(size)


def view_pixel_angle(camera, beta=(0.0, 0.0, 0.0)):
    """The smallest angle one output pixel spans in the scene's frame S over the view (radians):
    the angle a flat face may stray by before it shows (:func:`refinement_level`).

    A perspective pixel spans ``s/(1 + r²)`` radially at the point ``r`` of the image plane
    z = −1 (``s`` the plane's pixel size: :meth:`CameraModel.plane_params`), least at the
    corner farthest from the axis; an equirectangular one ``2π/W`` (less toward the poles in
    longitude, where a face's position changes less: the latitude step is taken).  The
    aberration magnifies the rest-frame sky by the Doppler factor D (the local scale of the
    aberration map), so in S a pixel spans that over D: the result is the smallest pixel over
    the largest D of the view (found on a grid of at most 32 columns of its rays), a bound
    that holds everywhere.

    Parameters
    ----------
    camera : CameraModel
    beta : sequence of float
        The observer's velocity.

    Examples
    --------
    >>> from starbow.addon.core.camera import CameraModel
    >>> cam = CameraModel(width=64, height=48, lens=18.0, sensor_width=36.0)
    >>> round(view_pixel_angle(cam) * 64, 6)  # the plane's 2 tan 45° over W, at r² = 1.5625
    0.780488
    >>> view_pixel_angle(cam, (0.9, 0, 0)) < view_pixel_angle(cam) / 2  # magnified abeam
    True
    """
    from dataclasses import replace  # noqa: PLC0415 - only here

    w = camera.width
    if camera.projection == "EQUIRECT":
        delta = math.pi / camera.height
    else:
        sx, sy, ox, oy = camera.plane_params()
        xs = (ox, ox + w * sx)
        ys = (oy, oy + camera.height * sy)
        r2 = max(x * x + y * y for x in xs for y in ys)
        delta = min(abs(float(sx)), abs(float(sy))) / (1.0 + r2)
    if not any(beta):
        return delta
    cw = min(w, 32)
    coarse = replace(camera, width=cw, height=max(1, round(camera.height * cw / w)))
    d_max = float(np.max(optics.doppler_factor(coarse.world_directions(), beta)))
    return delta / max(d_max, 1e-12)
