"""An analytic reference for a sphere moving uniformly past a camera (independent of Starbow).

Nothing here calls Starbow's physics: the sphere's image is found by intersecting each view ray
with the worldline of the contracted sphere (the light-cone condition solved as one quadratic
per ray), the observer's aberration by Lorentz-boosting photon four-momenta, and the colours by
integrating Planck's law against colour-science's CIE 1931 2° functions.

Set-up (c = 1): a sphere of rest radius ``R`` whose centre is at ``c0`` at the frame's time
``t0``, moving with ``beta_e``; in S it is an ellipsoid, contracted by ``1/gamma_e`` along
``beta_e``.  A photon reaching the camera at ``x_c`` at ``t0`` along the viewing direction
``d`` (camera → scene, in S) left the point ``x_c + s d`` at ``t0 − s``, when the centre was at
``c0 − beta_e s``; the point is on the sphere when ``y = (x_c − c0) + s (d + beta_e)`` satisfies
``|y_⊥|² + gamma_e² (y·u)² = R²``.  The smallest positive root ``s`` is the first surface the
ray meets.
"""

from __future__ import annotations

import math

import numpy as np


def gamma(beta):
    s = float(np.linalg.norm(beta))
    return 1.0 / math.sqrt(1.0 - s * s)


def boost_direction(d_obs, beta):
    """The rest-frame (S) viewing direction of light seen along ``d_obs`` by an observer moving
    with ``beta`` (photon four-momentum (1, −d) boosted from the observer's frame to S), and
    the observer's Doppler factor ``D = λ_obs / λ_S = E_S / E_obs``."""
    d_obs = np.asarray(d_obs, float)
    b = np.asarray(beta, float)
    s = np.linalg.norm(b)
    n_obs = -d_obs  # photon direction
    if s == 0:
        return d_obs.copy(), np.ones(d_obs.shape[:-1])
    g = 1 / math.sqrt(1 - s * s)
    u = b / s
    # boost from the observer's frame (moving with +beta in S) to S: velocity -beta
    p_par = n_obs @ u
    e_s = g * (1 + s * p_par)  # photon energy in S for unit observer-frame energy
    n_s_par = g * (p_par + s)
    n_s = n_obs + ((n_s_par - p_par)[..., None]) * u
    n_s = n_s / e_s[..., None]
    return -n_s, e_s


def first_hit(origins, dirs, centre, radius, beta_e):
    """Smallest positive s of each ray on the retarded, contracted sphere (NaN: no hit)."""
    b = np.asarray(beta_e, float)
    s_e = np.linalg.norm(b)
    g = gamma(b)
    u = b / s_e if s_e > 0 else np.array([1.0, 0.0, 0.0])
    p = np.asarray(origins, float) - np.asarray(centre, float)   # y(s) = p + s q
    q = np.asarray(dirs, float) + b
    # |y|² + (γ² − 1)(y·u)² = R²
    k = g * g - 1
    a2 = (q * q).sum(-1) + k * (q @ u) ** 2
    a1 = 2 * ((p * q).sum(-1) + k * (p @ u) * (q @ u))
    a0 = (p * p).sum(-1) + k * (p @ u) ** 2 - radius ** 2
    disc = a1 * a1 - 4 * a2 * a0
    ok = disc >= 0
    root = np.sqrt(np.where(ok, disc, 0.0))
    s1 = (-a1 - root) / (2 * a2)
    s2 = (-a1 + root) / (2 * a2)
    s = np.where(s1 > 0, s1, s2)
    return np.where(ok & (s > 0), s, np.nan)


def perspective_directions(width, height, rotation, sensor_width=36.0, lens=50.0,
                           supersample=1):
    """World viewing directions of a Blender perspective camera's pixels (sensor fit
    horizontal), ``(H, W, n, 3)`` for ``n = supersample²`` sub-pixel samples (rows top
    first)."""
    n = supersample
    off = (np.arange(n) + 0.5) / n
    xs = (np.arange(width)[:, None] + off[None, :]).reshape(-1)  # W*n
    ys = (np.arange(height)[:, None] + off[None, :]).reshape(-1)
    scale = sensor_width / lens / width  # plane units per pixel at z = −1
    X = (xs - width / 2) * scale
    Y = (height / 2 - ys) * scale
    XX, YY = np.meshgrid(X, Y)  # (H n, W n)
    cam = np.stack([XX, YY, -np.ones_like(XX)], -1)
    cam /= np.linalg.norm(cam, axis=-1, keepdims=True)
    world = cam @ np.asarray(rotation, float).T
    world = world.reshape(height, n, width, n, 3).transpose(0, 2, 1, 3, 4)
    return world.reshape(height, width, n * n, 3)


def sphere_image(dirs_obs, observer, centre, radius, beta_e, beta_obs=(0, 0, 0)):
    """Per pixel: the covered fraction, and the mean total Doppler factor D = D_obs · D_e of
    the covered samples (geometric mean; NaN where nothing is covered).

    ``dirs_obs``: ``(H, W, n, 3)`` observer-frame viewing directions (world axes).
    """
    d_rest, d_obs_factor = boost_direction(dirs_obs, beta_obs)
    d_rest = d_rest / np.linalg.norm(d_rest, axis=-1, keepdims=True)
    obs = np.broadcast_to(np.asarray(observer, float), d_rest.shape)
    s = first_hit(obs, d_rest, centre, radius, beta_e)
    hit = np.isfinite(s)
    b = np.asarray(beta_e, float)
    # the photon runs along k = −d_rest: the emitter's factor γ_e(1 − β_e·k)
    d_e = gamma(b) * (1 + d_rest @ b)
    total = d_obs_factor * d_e
    cover = hit.mean(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        log_mean = np.where(hit, np.log(total), 0.0).sum(-1) / hit.sum(-1)
    return cover, np.where(cover > 0, np.exp(log_mean), np.nan)
