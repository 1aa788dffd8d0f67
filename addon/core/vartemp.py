# SPDX-License-Identifier: GPL-3.0-or-later
"""Doppler colour of a continuously varying blackbody temperature (docs/physics.md, "The spectral model and where it approximates").

Pure numpy; never imports bpy or colour-science.

Model
-----
A basis channel of :mod:`.lut` has one temperature for all of its pixels.  A Blackbody node
whose *Temperature* is driven (a texture, an attribute, a Map Range, a driver) has a
temperature :math:`T(x)` of its own at every pixel, so the capture stores, besides its
directly seen colour :math:`c` (RGB), the per-pixel temperature as
:math:`A = Y(c) \\ln T` (luminance-weighted, so that antialiased edges and the bilinear
resampling of the maps average :math:`\\ln T` over the emitter's light, not over the
background; :math:`\\ln T = A / Y(c)` after resampling).

Planck closure (Weiskopf et al. 1999, eq. 3; :mod:`.spectra`):
:math:`D^{-5} B_\\lambda(\\lambda / D, T) = B_\\lambda(\\lambda, T/D)`, so the observed colour of
a blackbody at :math:`T` seen with Doppler factor :math:`D` is :math:`X(T/D)`, a function of
:math:`\\ln T - \\ln D` alone, and one 1-D table in :math:`\\ln T'` (:math:`T' = T/D`) serves
every :math:`(T, D)` pair.  The table holds, per node, the chromaticity-like
:math:`\\hat x(T') = X(T') / Y(T')` (RGB in the working space over its luminance, bounded),
:math:`\\ell(T') = \\ln Y(T')` (computed in the log domain: no underflow down to 1 K) and the
flag :math:`m(T)` of :data:`.lut.CHANNEL_FLOOR` (1 where :math:`\\hat x_c(T) \\le
\\varepsilon`, the ill-conditioned channels of :mod:`.lut`).  With
:math:`\\rho = e^{\\ell(T') - \\ell(T)} = Y(T/D)/Y(T)` the observed colour is, per channel,

.. math::

    c'_c = \\rho \\Big[ (1 - m_c(T))\\, c_c\\, \\frac{\\hat x_c(T')}{\\hat x_c(T)}
           + m_c(T) \\big( c_c + Y(c)\\, (\\hat x_c(T') - \\hat x_c(T)) \\big) \\Big],

which is exactly :meth:`.lut.DopplerLUT.apply` of a basis at temperature :math:`T` (ratio
:math:`X_c(D)/X_c(1)` in unflagged channels, luminance ratio plus cross term in flagged ones),
evaluated for each pixel's own :math:`T`.  Properties: the identity at :math:`D = 1` for every
content (to rounding, ~1e-16 relative, also where the flag is interpolated); blackbody content
:math:`c = s X(T)` maps to :math:`s X(T/D)`; a tint is kept as by the basis LUT.

Accuracy and table size
-----------------------
Every entry is interpolated linearly in :math:`\\ln T'` on a uniform grid covering
:math:`[T_{min}/D_{max}, T_{max} D_{max}]` (:data:`.lut.T_MIN`, :data:`.lut.T_MAX`, the D range
of :func:`.lut.d_range`).  Measured (``benchmarks/bench_vartemp.py``) against
``planck_rgb(T / D)`` integrated directly, for 200 temperatures in [1000, 40000] K and D
over the whole range, where the observed luminance is at least 1e-4 of the rest luminance:

====  ======================  =====================
size  max relative error of Y  max u'v' error
====  ======================  =====================
 513  2.2e-3                   1.2e-4
1025  5.1e-4                   2.6e-5
2049  1.2e-4                   8.4e-6
4097  3.5e-5                   1.8e-6
====  ======================  =====================

:data:`DEFAULT_SIZE` is 4097 (errors fall as h², and the image is small: 3 × 4097 texels).

Bounced light
-------------
Light that a varying emitter sends to the camera via other surfaces has no per-pixel
temperature.  :func:`nearest_basis_error` measures what happens when it is shifted as one
basis temperature instead of its own mixture of temperatures.

References
----------
D. Weiskopf, U. Kraus, H. Ruder, "Searchlight and Doppler effects in the visualization of
special relativity: a corrected derivation of the transformation of radiance", ACM TOG 18(3),
1999.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import colorspaces, lut, spectra

__all__ = [
    "DEFAULT_SIZE",
    "PlanckTable",
    "build_planck_table",
    "log_planck_xyz",
    "nearest_basis_error",
]

#: Nodes of the ln T' grid (odd; see the module docstring for the measured accuracy).
DEFAULT_SIZE = 4097
#: Rows of :meth:`PlanckTable.to_image_rows`: x̂, the flag m, ℓ = ln Y.
IMAGE_ROWS = 3
#: Below this luminance the weighted temperature A / Y(c) is not read (the pixel holds no
#: varying-temperature light); ln T then takes the table's lowest rest temperature.
Y_FLOOR = 1e-30


def log_planck_xyz(temperature_K) -> tuple[np.ndarray, np.ndarray]:
    """Planck XYZ in the log domain: ``(xyz / Y, ln Y)``, valid from 1 K to 1e9 K.

    :func:`.spectra.planck_xyz` returns exact zeros where the Wien tail falls below
    e^-600; here every sum is taken relative to its largest term, so ``ln Y`` stays finite
    (about −3 700 at 7 K) and the ratios ``X/Y``, ``Z/Y`` keep full precision.

    Examples
    --------
    >>> import numpy as np
    >>> from starbow.addon.core import spectra
    >>> r, ly = log_planck_xyz([6504.0])
    >>> bool(np.allclose(r[0] * np.exp(ly[0]), spectra.planck_xyz(6504.0), rtol=1e-12))
    True
    >>> bool(np.isfinite(log_planck_xyz([7.0])[1][0]))
    True
    """
    t = np.atleast_1d(np.asarray(temperature_K, dtype=np.float64))
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("temperatures must be finite and > 0 K")
    wl_nm, xb, yb, zb = spectra.load_cmfs()
    wl = wl_nm * 1e-9
    cmf = np.stack([xb, yb, zb], axis=1) * spectra.CMF_STEP_M  # (471, 3)
    shape = t.shape
    t = t.reshape(-1)
    ratio = np.empty((t.size, 3))
    log_y = np.empty(t.size)
    c2_over_l = spectra.C2 / wl
    log_pref = math.log(spectra.C1L) - 5.0 * np.log(wl)
    for s in range(0, t.size, 512):
        x = c2_over_l[None, :] / t[s:s + 512, None]
        log_b = log_pref[None, :] - x - np.log(-np.expm1(-x))  # ln B(λ, T)
        top = log_b.max(axis=1, keepdims=True)
        xyz = np.exp(log_b - top) @ cmf
        ratio[s:s + 512] = xyz / xyz[:, 1:2]
        log_y[s:s + 512] = top[:, 0] + np.log(xyz[:, 1])
    return ratio.reshape(shape + (3,)), log_y.reshape(shape)


@dataclass(frozen=True, eq=False)
class PlanckTable:
    """The 1-D Planck table in ln T' of a working space; build it with :func:`build_planck_table`.

    Attributes
    ----------
    working_space : str
    log_t : numpy.ndarray
        (size,) the uniform grid of ln T' (T' in K).
    chroma : numpy.ndarray
        (size, 3) :math:`\\hat x(T') = X(T')/Y(T')`, RGB over luminance.
    flag : numpy.ndarray
        (size, 3) 1.0 where :math:`\\hat x_c \\le` ``channel_floor``, else 0.0.
    log_y : numpy.ndarray
        (size,) :math:`\\ell = \\ln Y(T')`, Y as :func:`.spectra.planck_xyz` (absolute).
    luminance : numpy.ndarray
        (3,) the working space's luminance weights w, :math:`Y(c) = w \\cdot c`.
    channel_floor : float
    beta_max : float
    """

    working_space: str
    log_t: np.ndarray
    chroma: np.ndarray
    flag: np.ndarray
    log_y: np.ndarray
    luminance: np.ndarray
    channel_floor: float
    beta_max: float

    @property
    def size(self) -> int:
        return self.log_t.shape[0]

    @property
    def log_t_min(self) -> float:
        return float(self.log_t[0])

    @property
    def log_t_max(self) -> float:
        return float(self.log_t[-1])

    @property
    def d_range(self) -> tuple[float, float]:
        """The D range this table covers (:func:`.lut.d_range` of ``beta_max``)."""
        return lut.d_range(self.beta_max)

    def lookup(self, log_t):
        """``(chroma, flag, log_y)`` at ln T' (any shape), linear in ln T', clamped at the ends."""
        lt = np.asarray(log_t, dtype=np.float64)
        h = (self.log_t[-1] - self.log_t[0]) / (self.size - 1)
        u = np.clip((lt - self.log_t[0]) / h, 0.0, self.size - 1)
        i0 = np.minimum(np.floor(u).astype(np.intp), self.size - 2)
        f = (u - i0)[..., None]
        lerp = lambda a: a[i0] * (1.0 - f) + a[i0 + 1] * f  # noqa: E731
        return lerp(self.chroma), lerp(self.flag), lerp(self.log_y[:, None])[..., 0]

    def rest_log_t(self, log_t) -> np.ndarray:
        """ln T clamped to the supported rest temperatures [:data:`.lut.T_MIN`, :data:`.lut.T_MAX`]."""
        return np.clip(np.asarray(log_t, dtype=np.float64), math.log(lut.T_MIN),
                       math.log(lut.T_MAX))

    def apply(self, colour, weighted_log_t, d, effects: str = "all") -> np.ndarray:
        """The observed colour of varying-temperature light (the module docstring's equation).

        Parameters
        ----------
        colour : array_like
            (..., 3) the light's rest-frame RGB c.
        weighted_log_t : array_like
            (...) :math:`A = Y(c) \\ln T` (T in K); ln T = A / Y(c), clamped to
            [T_MIN, T_MAX].
        d : array_like
            Doppler factor, broadcastable to ``colour.shape[:-1]``; clamped to
            :attr:`d_range`.
        effects : {'all', 'doppler', 'geometry'}
            As :meth:`.lut.DopplerLUT.apply`.

        Returns
        -------
        numpy.ndarray
            (..., 3) float64.

        Examples
        --------
        >>> import numpy as np
        >>> from starbow.addon.core import colorspaces
        >>> table = build_planck_table()
        >>> c = colorspaces.planck_rgb(3000.0)           # a 3000 K blackbody, absolute
        >>> a = float(c @ table.luminance) * np.log(3000.0)
        >>> out = table.apply(c, a, 1.5)
        >>> bool(np.allclose(out, colorspaces.planck_rgb(2000.0), rtol=1e-4))
        True
        >>> bool(np.allclose(table.apply(c, a, 1.0), c, rtol=1e-14))  # the identity at D = 1
        True
        """
        if effects not in lut.EFFECTS:
            raise ValueError(f"effects must be one of {lut.EFFECTS}, got {effects!r}")
        c = np.asarray(colour, dtype=np.float64)
        if c.shape[-1:] != (3,):
            raise ValueError(f"colour must have shape (..., 3), got {c.shape}")
        if effects == "geometry":
            return c.copy()
        y = c @ self.luminance
        a = np.asarray(weighted_log_t, dtype=np.float64)
        ok = np.abs(y) > Y_FLOOR
        lt = self.rest_log_t(np.where(ok, a / np.where(ok, y, 1.0), 0.0))
        d_min, d_max = self.d_range
        dc = np.clip(np.asarray(d, dtype=np.float64), d_min, d_max)
        x0, m, l0 = self.lookup(lt)
        x1, _, l1 = self.lookup(lt - np.log(dc))
        rho = np.exp(l1 - l0)[..., None]
        safe = np.maximum(x0, 0.5 * self.channel_floor)
        out = rho * ((1.0 - m) * c * x1 / safe + m * (c + y[..., None] * (x1 - x0)))
        if effects == "doppler":
            out = out * (dc**5)[..., None]
        return out

    def to_image_rows(self) -> np.ndarray:
        """The table as float32 RGBA pixels, shape (3, size, 4), Blender's row order.

        Row 0: :attr:`chroma`; row 1: :attr:`flag`; row 2: :attr:`log_y` in R, G and B.
        Texel i holds node ``log_t[i]``; sample at u = (i + ½)/size (the "Starbow LUT
        Position" group with Log D Min/Max = :attr:`log_t_min`, :attr:`log_t_max` and ``T'``
        as its Doppler Factor input) and v = (row + ½)/3.
        """
        rows = np.ones((IMAGE_ROWS, self.size, 4), dtype=np.float32)
        rows[0, :, :3] = self.chroma
        rows[1, :, :3] = self.flag
        rows[2, :, :3] = self.log_y[:, None]
        return rows


def build_planck_table(working_space: str = colorspaces.DEFAULT_WORKING_SPACE,
                       size: int = DEFAULT_SIZE, beta_max: float = lut.DEFAULT_BETA_MAX,
                       channel_floor: float = lut.CHANNEL_FLOOR) -> PlanckTable:
    """Build the ln T' table for rest temperatures in [T_MIN, T_MAX] and |β| ≤ ``beta_max``.

    Raises
    ------
    ValueError
        size < 3 or not an integer, unknown working space, bad ``beta_max``, negative floor.
    """
    if isinstance(size, bool) or int(size) != size or size < 3:
        raise ValueError(f"size must be an integer >= 3, got {size!r}")
    if not channel_floor >= 0.0:
        raise ValueError(f"channel_floor must be >= 0, got {channel_floor!r}")
    d_min, d_max = lut.d_range(beta_max)
    m = colorspaces.xyz_to_rgb_matrix(working_space)
    w = colorspaces.luminance_weights(working_space)
    log_t = np.linspace(math.log(lut.T_MIN / d_max), math.log(lut.T_MAX * d_max), int(size))
    ratio, log_y_xyz = log_planck_xyz(np.exp(log_t))
    rgb = ratio @ m.T  # RGB / Y_xyz
    y_rgb = rgb @ w  # = 1 up to the matrices' rounding; keep Y(c) = w·c exact
    chroma = rgb / y_rgb[:, None]
    log_y = log_y_xyz + np.log(y_rgb)
    flag = (chroma <= channel_floor).astype(np.float64)
    for a in (log_t, chroma, flag, log_y, w):
        a.flags.writeable = False
    return PlanckTable(working_space, log_t, chroma, flag, log_y, w, float(channel_floor),
                       float(beta_max))


def nearest_basis_error(temperatures, weights, basis_temperature, d,
                        working_space: str = colorspaces.DEFAULT_WORKING_SPACE,
                        lut_size: int = lut.DEFAULT_SIZE):
    """Error of shifting a mixture of blackbodies as one basis temperature.

    The light is :math:`\\sum_i w_i\\, \\mathrm{Planck}(T_i)` (weights by luminance:
    :math:`w_i` is the share of the rest luminance at :math:`T_i`); the exact observed light is
    :math:`\\sum_i w_i\\, \\mathrm{Planck}(T_i/D) / Y(T_i)`, the approximation treats the
    whole mixture as the basis :math:`T_b` (:meth:`.lut.DopplerLUT.apply`: c ⊙ X_b(D)/X_b(1)).

    ``lut_size``: the basis LUT's size (a smaller one is quicker and adds its own
    interpolation error, :mod:`.lut`).

    Returns
    -------
    duv, dy : numpy.ndarray
        Per D: the CIE 1976 u'v' distance and the relative luminance error of the
        approximation against the exact light.

    Examples
    --------
    >>> duv, dy = nearest_basis_error([5000.0], [1.0], 5000.0, [0.5, 2.0])
    >>> bool(np.all(duv < 1e-5) and np.all(np.abs(dy) < 1e-3))
    True
    """
    t = np.asarray(temperatures, dtype=np.float64)
    wt = np.asarray(weights, dtype=np.float64)
    wt = wt / wt.sum()
    dd = np.atleast_1d(np.asarray(d, dtype=np.float64))
    rest = spectra.planck_xyz(t)
    light = (wt[:, None] * rest / rest[:, 1:2]).sum(axis=0)  # XYZ of the mixture, Y = 1
    exact = np.einsum("i,dic->dc", wt / rest[:, 1], spectra.planck_xyz(t[None, :] / dd[:, None]))
    basis = lut.build_lut([basis_temperature], working_space, size=lut_size)
    m = colorspaces.xyz_to_rgb_matrix(working_space)
    c = light @ m.T
    approx_rgb = basis.apply(np.broadcast_to(c, (1, dd.size, 3)), dd)
    approx = approx_rgb @ np.linalg.inv(m).T

    def uv(xyz):
        den = xyz[..., 0] + 15 * xyz[..., 1] + 3 * xyz[..., 2]
        return np.stack([4 * xyz[..., 0] / den, 9 * xyz[..., 1] / den], axis=-1)

    duv = np.linalg.norm(uv(approx) - uv(exact), axis=-1)
    dy = approx[..., 1] / exact[..., 1] - 1.0
    return duv, dy
