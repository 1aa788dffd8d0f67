"""An exact reference for a box moving uniformly past a camera (independent of Starbow).

Like :mod:`.moving_sphere`, nothing here calls Starbow's physics: each view ray is intersected
with the *worldline* of the box.  A photon reaching the camera at ``x_c`` at the frame's time
``t0`` along the viewing direction ``d`` (camera → scene, a unit vector in the world frame S)
left the point ``x_c + s d`` at ``t0 − s`` (c = 1), when the box's origin was at
``o − beta_e s``.  Relative to the origin then, the point is ``y(s) = (x_c − o) + s (d + beta_e)``
in S; the box is contracted by ``1/gamma_e`` along ``beta_e`` in S, so in its rest frame the
point is at ``y + (gamma_e − 1)(y·u) u`` (``u`` the unit velocity), and in the box's own axes at
``R^T`` of that.  That is affine in ``s``, so the first surface the ray meets is the entry of a
ray into an axis-aligned box (the slab method), exact: no mesh, no subdivision, no Starbow.

The light's Doppler factor at the box is ``D_e = gamma_e (1 + beta_e·d)`` (the photon runs along
``−d``); an observer's own motion is :func:`.moving_sphere.boost_direction`.
"""

from __future__ import annotations

import math

import numpy as np


def _gamma(beta):
    s = float(np.linalg.norm(beta))
    return 1.0 / math.sqrt((1.0 - s) * (1.0 + s))


def to_rest_affine(origins, dirs, origin, beta_e, rotation=None):
    """``(p, q)``: the ray's point at path length ``s`` is ``p + s q`` in the box's own axes
    (rest frame, relative to its origin) — see the module docstring."""
    b = np.asarray(beta_e, float)
    speed = float(np.linalg.norm(b))
    p = np.asarray(origins, float) - np.asarray(origin, float)
    q = np.asarray(dirs, float) + b
    if speed > 0:
        u = b / speed
        k = _gamma(b) - 1.0
        p = p + k * (p @ u)[..., None] * u
        q = q + k * (q @ u)[..., None] * u
    if rotation is not None:  # world axes → the box's own axes (row vectors: v @ R = R^T v)
        r = np.asarray(rotation, float)
        p, q = p @ r, q @ r
    return p, q


def box_first_hit(origins, dirs, origin, half, beta_e, rotation=None):
    """The first entry of each ray into the moving box ``|x_i| <= half_i`` (its own axes).

    Parameters
    ----------
    origins, dirs : array_like, (..., 3)
        Ray origins and unit directions in S (world axes).
    origin : (3,)
        The box's origin at the frame's time.
    half : float or (3,)
        Half-sizes along the box's own axes.
    beta_e : (3,)
        The box's velocity over c (world axes).
    rotation : (3, 3), optional
        World ← own axes (the object's rotation matrix); the identity by default.

    Returns
    -------
    s : ndarray (...)
        Path length to the hit (NaN: no hit in front of the camera).
    face : ndarray of int (...)
        ``2·axis + (1 if the + face else 0)`` of the face entered (−1: no hit).
    local : ndarray (..., 3)
        The hit point in the box's own axes (rest frame).
    """
    p, q = to_rest_affine(origins, dirs, origin, beta_e, rotation)
    h = np.broadcast_to(np.asarray(half, float), (3,))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - p) / q
        t2 = (h - p) / q
    lo = np.fmin(t1, t2)
    hi = np.fmax(t1, t2)
    # a ray parallel to a slab: inside it for all s, or never
    par = q == 0
    inside = np.abs(p) <= h
    lo = np.where(par, np.where(inside, -np.inf, np.inf), lo)
    hi = np.where(par, np.where(inside, np.inf, -np.inf), hi)
    axis = np.argmax(lo, axis=-1)
    t_in = np.take_along_axis(lo, axis[..., None], -1)[..., 0]
    t_out = hi.min(axis=-1)
    hit = (t_in <= t_out) & (t_in > 0)
    s = np.where(hit, t_in, np.nan)
    local = p + np.nan_to_num(s)[..., None] * q
    q_axis = np.take_along_axis(q, axis[..., None], -1)[..., 0]
    face = np.where(hit, 2 * axis + (q_axis < 0), -1)
    return s, face, local


def face_coordinates(face, local, half):
    """The two in-face coordinates of hit points, each scaled to [0, 1] (the face's next two
    axes in cyclic order, ``(axis + 1) % 3`` and ``(axis + 2) % 3``)."""
    h = np.broadcast_to(np.asarray(half, float), (3,))
    axis = np.where(face >= 0, face // 2, 0)
    a, b = (axis + 1) % 3, (axis + 2) % 3
    ua = np.take_along_axis(local, a[..., None], -1)[..., 0] / h[a]
    ub = np.take_along_axis(local, b[..., None], -1)[..., 0] / h[b]
    return 0.5 * (ua + 1.0), 0.5 * (ub + 1.0)


def checker_cells(face, local, half, cells):
    """The ``(i, j)`` cell of a ``cells`` × ``cells`` checker on the face of each hit (along
    :func:`face_coordinates`' two coordinates; meaningless where ``face`` is −1)."""
    u, v = face_coordinates(face, local, half)
    i = np.clip(np.floor(u * cells), 0, cells - 1).astype(int)
    j = np.clip(np.floor(v * cells), 0, cells - 1).astype(int)
    return i, j


def checker_parity(face, local, half, cells):
    """Parity ``(i + j) % 2`` of the checker cell of each hit (−1: none): 0 on a face's centre
    and corners when ``cells`` is odd, whatever the face's orientation."""
    i, j = checker_cells(face, local, half, cells)
    return np.where(face >= 0, (i + j) % 2, -1)


def emitter_doppler(dirs, beta_e):
    """``D_e = gamma_e (1 + beta_e·d)`` of light seen along ``dirs`` (S) from an emitter moving
    with ``beta_e``."""
    b = np.asarray(beta_e, float)
    return _gamma(b) * (1.0 + np.asarray(dirs, float) @ b)
