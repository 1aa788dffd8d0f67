# SPDX-License-Identifier: GPL-3.0-or-later
"""Special-relativistic optics of a moving observer: aberration, Doppler factor, velocity addition.

Conventions (docs/physics.md, "The physics model"):

* ``beta`` is the observer's velocity over c, a 3-vector in world coordinates, ``|beta| < 1``.
* ``d_obs`` is a unit *viewing* direction (eye → scene) in the observer's frame with world-aligned
  axes; ``d_rest`` is the viewing direction in the scene's rest frame S along which that light
  arrives.  Photons propagate along ``n = -d``.

All functions take directions of any shape ``(..., 3)`` and a single ``beta`` of shape ``(3,)``
(or any shape broadcastable against the directions), compute in float64, and never import bpy.

Numerical stability
-------------------
The only dangerous quantities are ``1 - beta * mu`` and ``mu - beta`` (``mu = d . u_hat``) as
``|beta| -> 1`` and ``mu -> 1``: both are differences of numbers close to 1.  They are formed from
``1 - |beta|`` (computed from the norm, exact to one rounding) and ``1 - mu``, so both stay accurate to a few ulp
*relative* to their own size even at ``|beta| = 1 - 1e-9``.  For unit vectors ``d`` and ``w``,
``1 - d.w = |d - w|^2 / 2`` is used, which has no cancellation anywhere.  ``gamma`` comes from
``(1 - b)(1 + b)``, never from ``1 - b**2``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BETA_MAX",
    "validate_beta",
    "gamma",
    "aberrate",
    "obs_to_rest",
    "rest_to_obs",
    "doppler_factor",
    "doppler_factor_rest",
    "observer_to_rest",
    "rapidity",
    "add_velocities",
]

#: The largest speed the optics accept.  Beyond ``1 - 1e-9`` float64 cannot represent
#: ``1 - |beta|`` to better than ~1e-7 relative accuracy.
BETA_MAX = 1.0 - 1e-9

_EPS = np.finfo(np.float64).eps


def validate_beta(beta, *, name="beta"):
    """Return ``beta`` as a float64 array of shape ``(..., 3)``, or raise ``ValueError``.

    Parameters
    ----------
    beta : array_like
        Velocity over c, shape ``(3,)`` or ``(..., 3)``.
    name : str
        Name used in error messages.

    Raises
    ------
    ValueError
        Wrong shape, NaN or infinite components, or ``|beta| >= 1`` (``> BETA_MAX``).
    """
    b = np.asarray(beta, dtype=np.float64)
    if b.ndim == 0 or b.shape[-1] != 3:
        raise ValueError(f"{name} must be a 3-vector (shape (..., 3)), got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ValueError(f"{name} has NaN or infinite components: {b.tolist()}")
    speed = np.linalg.norm(b, axis=-1)
    if np.any(speed > BETA_MAX):
        worst = float(np.max(speed))
        raise ValueError(
            f"|{name}| must be below 1 (at most {BETA_MAX!r}); got |{name}| = {worst!r}"
        )
    return b


def _validate_dirs(d, name):
    v = np.asarray(d, dtype=np.float64)
    if v.ndim == 0 or v.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got shape {v.shape}")
    n2 = np.einsum("...i,...i->...", v, v)
    if not np.all(np.isfinite(n2)):  # a NaN or infinite component makes |d|^2 non-finite
        raise ValueError(f"{name} has NaN or infinite components")
    if np.any(n2 == 0.0):
        raise ValueError(f"{name} contains zero-length directions")
    # Directions already unit to a few ulp are used as given (so that beta = 0 is bit-exact,
    # and the common case skips a division).
    off = np.abs(n2 - 1.0) > 8 * _EPS
    if np.any(off):
        v = v / np.sqrt(np.where(off, n2, 1.0))[..., None]
    return v


def _speed_parts(b):
    """Return (|beta|, 1 - |beta|, u_hat) with u_hat = 0 where beta = 0."""
    # Scale by the largest component first so that tiny speeds (1e-200) do not underflow.
    m = np.max(np.abs(b), axis=-1, keepdims=True)
    bs = np.divide(b, m, out=np.zeros_like(b), where=m > 0)
    ns = np.sqrt(np.einsum("...i,...i->...", bs, bs))[..., None]
    u = np.divide(bs, ns, out=np.zeros_like(b), where=ns > 0)
    speed = m * ns
    return speed, 1.0 - speed, u


def gamma(beta):
    r"""Lorentz factor :math:`\gamma = 1/\sqrt{(1-|\beta|)(1+|\beta|)}`.

    Parameters
    ----------
    beta : array_like
        Velocity over c, shape ``(..., 3)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(...)``.
    """
    b = validate_beta(beta)
    s = np.linalg.norm(b, axis=-1)
    return 1.0 / np.sqrt((1.0 - s) * (1.0 + s))


def _mu_parts(v, u, sign=1.0):
    """``mu = d.u`` and ``1 - sign*mu`` without cancellation: ``1 - d.w = |d - w|^2 / 2``."""
    mu = np.einsum("...i,...i->...", v, u)[..., None]
    diff = v - sign * u
    return mu, 0.5 * np.einsum("...i,...i->...", diff, diff)[..., None]


def _kernel(v, b, *, want_dir=True, want_doppler=True):
    """Shared core of aberration and Doppler factor for validated ``v`` and ``b``.

    The image-sized case (one velocity for many directions) runs on contiguous component planes
    with in-place arithmetic; that is what makes a 1920×1080 view cost tens of milliseconds.
    """
    if b.shape != (3,):
        return _kernel_broadcast(v, b, want_dir, want_doppler)
    speed, one_minus_b, u = _speed_parts(b)
    s, omb = float(speed[0]), float(one_minus_b[0])
    shape = v.shape[:-1]
    vt = np.ascontiguousarray(v.reshape(-1, 3).T)  # (3, N) planes
    # 1 - mu = |d - u|^2 / 2 (no cancellation anywhere on the sphere).
    omm = np.zeros(vt.shape[1])
    for k in range(3):
        t = vt[k] - u[k]
        t *= t
        omm += t
    omm *= 0.5
    # 1 - beta*mu = (1 - beta) + beta*(1 - mu): a sum of non-negative terms.
    den = omm * s
    den += omb
    inv_gamma = np.sqrt(omb * (1.0 + s))
    out_dir = out_d = None
    if want_dir:
        # d' ∝ d_perp/gamma + (mu - beta) u = d/gamma + ((mu - beta) - mu/gamma) u, with
        # mu - beta = (1 - beta) - (1 - mu); the common positive factor 1/(1 - beta mu) drops
        # out in the normalisation.
        a = omb - omm
        a -= (1.0 - omm) * inv_gamma
        out = vt * inv_gamma
        for k in range(3):
            out[k] += a * u[k]
        n2 = out[0] * out[0]
        n2 += out[1] * out[1]
        n2 += out[2] * out[2]
        out *= 1.0 / np.sqrt(n2)
        out_dir = out.T.reshape(shape + (3,))
    if want_doppler:
        den *= 1.0 / inv_gamma
        out_d = den.reshape(shape)
    return out_dir, out_d


def _kernel_broadcast(v, b, want_dir, want_doppler):
    """:func:`_kernel` for velocities of shape ``(..., 3)`` broadcast against the directions."""
    speed, one_minus_b, u = _speed_parts(b)
    mu, one_minus_mu = _mu_parts(v, u)
    inv_gamma = np.sqrt(one_minus_b * (1.0 + speed))
    den = one_minus_b + speed * one_minus_mu
    out_dir = out_d = None
    if want_dir:
        a = (one_minus_b - one_minus_mu) - mu * inv_gamma
        out_dir = v * inv_gamma + a * u
        out_dir /= np.sqrt(np.einsum("...i,...i->...", out_dir, out_dir))[..., None]
        out_dir = np.where(speed > 0, out_dir, v)
    if want_doppler:
        out_d = np.where(speed[..., 0] > 0, (den / inv_gamma)[..., 0], 1.0)
    return out_dir, out_d


def aberrate(d, beta):
    r"""Transform viewing directions from a frame moving with ``beta`` to the frame it moves in.

    With :math:`\hat u = \beta/|\beta|`, :math:`\mu = d\cdot\hat u` and
    :math:`d_\perp = d - \mu\hat u`, the relativistic velocity addition of the photon's
    propagation direction :math:`n = -d` (docs/physics.md, "The physics model";
    :math:`n_{rest} = [n_\perp/\gamma + (n\cdot\hat u + \beta)\hat u]/(1 + \beta\, n\cdot\hat u)`)
    gives, for the viewing direction,

    .. math:: d' = \frac{d_\perp/\gamma + (\mu - \beta)\,\hat u}{1 - \beta\mu},

    which along the motion is the seed's eq. (1), :math:`\cos\theta' = (\cos\theta - \beta)/
    (1 - \beta\cos\theta)`.  The direction of motion and its antipode are fixed points.

    Parameters
    ----------
    d : array_like
        Viewing directions, shape ``(..., 3)``; normalised here.
    beta : array_like
        Velocity over c of the frame ``d`` is given in, relative to the target frame.

    Returns
    -------
    numpy.ndarray
        Unit viewing directions in the target frame, shape of ``d`` broadcast with ``beta``.
        For ``beta = 0`` and unit ``d`` the result is bit-identical to ``d``.

    Raises
    ------
    ValueError
        Bad ``beta`` (see :func:`validate_beta`), bad shapes, NaN, or zero-length directions.
    """
    v = _validate_dirs(d, "d")
    b = validate_beta(beta)
    if not np.any(b):
        return np.broadcast_to(v, np.broadcast_shapes(v.shape, b.shape)).copy()
    return _kernel(v, b, want_doppler=False)[0]


def obs_to_rest(d_obs, beta):
    """Viewing directions in the observer's frame → the rest frame S (:func:`aberrate` by beta)."""
    return aberrate(d_obs, beta)


def rest_to_obs(d_rest, beta):
    """Viewing directions in the rest frame S → the observer's frame (:func:`aberrate` by −beta).

    Examples
    --------
    Public check 3: a rest-frame direction at 90° to the motion is seen 25.84° from it.

    >>> import numpy as np
    >>> d = rest_to_obs([1.0, 0.0, 0.0], [0.0, 0.0, 0.9])
    >>> f"{np.degrees(np.arccos(d[2])):.2f}"
    '25.84'
    """
    return aberrate(d_rest, -validate_beta(beta))


def doppler_factor(d_obs, beta):
    r"""Doppler factor :math:`D = \lambda_{obs}/\lambda_{rest} = \gamma(1 - \beta\cdot d_{obs})`.

    This is the seed's definition, evaluated from the observer-frame direction.  Looking along
    the motion :math:`D = \gamma(1-\beta) < 1` (blueshift); backward :math:`\gamma(1+\beta)`.
    :math:`1 - \beta\mu` is formed without cancellation (module docstring).

    Parameters
    ----------
    d_obs : array_like
        Viewing directions in the observer's frame, shape ``(..., 3)``.
    beta : array_like
        Observer velocity over c.

    Returns
    -------
    numpy.ndarray
        Shape ``(...)``; exactly 1 for ``beta = 0``.

    References
    ----------
    .. [1] D. Weiskopf, "Fast Visualization of Special Relativistic Effects on Geometry and
       Illumination", Data Visualization 2000 (Proc. VisSym), eq. (2).

    Examples
    --------
    Public check 2 (docs/physics.md, "Public physics checks"): ahead and behind at β = 0.9, and
    their product.

    >>> ahead, behind = doppler_factor([[0, 0, 1], [0, 0, -1]], [0, 0, 0.9])
    >>> f"{ahead:.5f} {behind:.5f} {ahead * behind:.12f}"
    '0.22942 4.35890 1.000000000000'
    """
    return _kernel(_validate_dirs(d_obs, "d_obs"), validate_beta(beta), want_dir=False)[1]


def observer_to_rest(d_obs, beta):
    """``(obs_to_rest(d_obs, beta), doppler_factor(d_obs, beta))`` in one pass (the lens's need)."""
    v = _validate_dirs(d_obs, "d_obs")
    b = validate_beta(beta)
    if not np.any(b):
        shape = np.broadcast_shapes(v.shape, b.shape)
        return np.broadcast_to(v, shape).copy(), np.ones(shape[:-1])
    return _kernel(v, b)


def doppler_factor_rest(d_rest, beta):
    r"""Doppler factor from the rest-frame direction: :math:`D = 1/(\gamma(1 + \beta\cdot d_{rest}))`.

    Equivalent to :func:`doppler_factor` at ``d_obs = rest_to_obs(d_rest, beta)``; with the
    photon's propagation angle :math:`\theta` in S this is docs/physics.md's
    :math:`1/(\gamma(1-\beta\cos\theta))`.  ``1 + mu = |d + u|^2 / 2`` avoids cancellation.
    """
    v = _validate_dirs(d_rest, "d_rest")
    b = validate_beta(beta)
    speed, one_minus_b, u = _speed_parts(b)
    _, one_plus_mu = _mu_parts(v, u, sign=-1.0)
    one_plus_bmu = one_minus_b + speed * one_plus_mu
    g = 1.0 / np.sqrt(one_minus_b * (1.0 + speed))
    out = (1.0 / (g * one_plus_bmu))[..., 0]
    return np.where(speed[..., 0] > 0, out, 1.0)


def rapidity(beta):
    r"""Rapidity :math:`\eta = \operatorname{artanh}|\beta|` (collinear boosts add rapidities)."""
    b = validate_beta(beta)
    return np.arctanh(np.linalg.norm(b, axis=-1))


def add_velocities(beta1, beta2):
    r"""Relativistic velocity addition :math:`\beta_1 \oplus \beta_2` (Einstein).

    The velocity, relative to S, of a frame moving with ``beta2`` relative to a frame that
    moves with ``beta1`` relative to S:

    .. math:: \beta_1\oplus\beta_2 = \frac{\beta_1 + \beta_2/\gamma_1
              + \frac{\gamma_1}{1+\gamma_1}(\beta_1\cdot\beta_2)\,\beta_1}{1 + \beta_1\cdot\beta_2}.

    For collinear velocities this is :math:`\tanh(\eta_1 + \eta_2)`.
    """
    b1 = validate_beta(beta1, name="beta1")
    b2 = validate_beta(beta2, name="beta2")
    s1 = np.linalg.norm(b1, axis=-1, keepdims=True)
    g1 = 1.0 / np.sqrt((1.0 - s1) * (1.0 + s1))
    dot = np.sum(b1 * b2, axis=-1, keepdims=True)
    return (b1 + b2 / g1 + (g1 / (1.0 + g1)) * dot * b1) / (1.0 + dot)
