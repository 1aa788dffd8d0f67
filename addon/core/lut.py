# SPDX-License-Identifier: GPL-3.0-or-later
"""The Doppler–searchlight lookup table of the Planck basis (docs/physics.md, "The spectral model and where it approximates").

Pure numpy; never imports bpy or colour-science.

Model
-----
The capture gives, per basis j (a Planck spectrum at temperature :math:`T_j`), the RGB
radiance :math:`c_j` that reaches the camera.  With the searchlight transformation
:math:`L_{\\lambda,obs}(\\lambda) = D^{-5} L_{\\lambda,rest}(\\lambda/D)`, a blackbody at
:math:`T_j` is observed as a blackbody at :math:`T_j/D`, so with

.. math::  X_j(D) = \\mathrm{RGB}\\big(\\mathrm{Planck}(T_j / D)\\big)

the renderer outputs

.. math::  c' = \\sum_j c_j \\odot \\frac{X_j(D)}{X_j(1)}.

This is exact for blackbody emitters and grey surfaces (:math:`c_j = s X_j(1)`), is the
identity at :math:`D = 1`, and keeps a coloured surface's per-channel tint
(:math:`c_j = a \\odot X_j(1) \\mapsto a \\odot X_j(D)`).  It is an approximation for
everything else: a surface's reflectance is only known through three RGB samples, so the
spectrum it reflects is assumed to be "Planck times a per-channel constant".

Ill-conditioned channels
------------------------
The per-channel ratio :math:`X_{j,c}(D)/X_{j,c}(1)` fails where :math:`X_{j,c}(1)` is
near zero or negative, i.e. where Planck(:math:`T_j`) lies near or outside the working
space's gamut.  Measured (``benchmarks/measure_lut_size.py``), :math:`X_{j,c}(1)/Y_j(1)`:

=================  ===========================================================
Linear Rec.709     blue < 0 for T < 1900 K (-0.090 at 1060 K; -8e-5 at 1900 K:
                   the ratio is ±∞-like there); green 0.040 at 1000 K
Linear Rec.2020    blue -0.0017 at 1000 K, crosses 0 at ~1050 K, 0.034 at 1500 K
ACEScg             every channel > 0; blue 0.021 at 1000 K
=================  ===========================================================

With such a denominator any mismatch between the captured :math:`c_{j,c}` and
:math:`s X_{j,c}(1)` (Blender's blackbody fit is a few 1e-3 off, surfaces are tinted, render
noise) is amplified without bound, and sign flips where the two signs differ.

Rule.  A channel is *flagged* when :math:`X_{j,c}(1) \\le \\varepsilon\\, Y_j(1)` with
:math:`\\varepsilon` = :data:`CHANNEL_FLOOR` = 0.05 (5 % of the basis's luminance).  Then the
gain of an unflagged per-channel ratio over the luminance ratio,
:math:`(X_c(D)/Y(D)) / (X_c(1)/Y(1))`, is at most 41 (measured over T and the whole D range),
so a mismatch of 3e-3 Y stays a few % of the output channel.  Flagged with ε = 0.05: Rec.709
blue below 2130 K and green below ~1010 K; Rec.2020 blue below 1620 K; ACEScg blue below
1420 K; nothing above 2130 K in any space.

Write the captured colour as its blackbody part plus a residual, :math:`c_j = t X_j(1) + r` with
:math:`t = Y(c_j)/Y_j(1)` (the basis's luminance amount, :math:`Y(c) = w \\cdot c` with the
working space's luminance weights w).  The blackbody part always shifts exactly; the residual
of a flagged channel scales with the luminance ratio :math:`\\rho = Y_j(D)/Y_j(1)` instead of its
own ratio.  Per channel c that is

.. math::

    c'_{j,c} = c_{j,c}\\, R_{j,c}(D) + Y(c_j)\\, Q_{j,c}(D), \\qquad
    \\begin{cases}
    R = X_c(D)/X_c(1),\\; Q = 0 & \\text{unflagged (the plain model)} \\\\
    R = \\rho(D),\\; Q = \\big(X_c(D) - \\rho(D) X_c(1)\\big) / Y(1) & \\text{flagged}
    \\end{cases}

:attr:`DopplerLUT.ratio` holds R and :attr:`DopplerLUT.cross` holds Q.  Properties: the
identity at D = 1 holds exactly for every content (R = 1, Q = 0 there); blackbody and grey
content :math:`c_j = s X_j(1)` maps to :math:`s X_j(D)` exactly in every channel, flagged or
not; a tinted surface keeps its tint exactly in unflagged channels, and in a flagged channel
the light that the shift creates takes the surface's luminance-average tint (the RGB capture
holds no information about that channel's reflectance there).  Everything stays bounded.

Accuracy and table size
-----------------------
:math:`X_j(D)` is tabulated on a grid uniform in :math:`\\ln D` and interpolated linearly in
:math:`\\ln D`.  :data:`DEFAULT_SIZE` was measured (``benchmarks/measure_lut_size.py``) as the
smallest "nice" size with CIE ΔE2000 < 0.1 between the interpolated colour and
``planck_rgb(T / D)`` for all T in [1000, 40000] K and all D for :math:`|\\beta| \\le 0.9999`.
ΔE needs an absolute scale: both colours are multiplied by the same factor
:math:`0.5 / \\max(Y_{direct}(D),\\, 10^{-4}\\, Y_j(1))` and compared in CIELAB (D65 white,
:math:`Y_n = 1`).  So wherever the observed colour is at least 1e-4 (~13 stops) of the
emitter's rest-frame luminance, it is judged at mid-grey exposure: ΔE then measures
chromaticity and *relative* luminance error, independent of the searchlight's enormous
brightness range.  Fainter colours (a red emitter redshifted to black: at D = 141 a 1000 K
body is 7 K) are judged at the exposure that puts 1e-4 of the rest luminance at mid-grey,
since the linear interpolation of an exponentially vanishing Wien tail has large relative
error that no exposure showing anything else could reveal.  The worst case is the reddest
basis (1000 K) around D ≈ 1.44, where the Wien tail is steep (d ln Y / d ln D ≈ -33) and Y has
just fallen below the floor (4e-5 of the rest luminance).  Measured worst ΔE2000 (33
temperatures, 3 points per cell; the same in all three working spaces, since the linear
interpolation commutes with the RGB matrix and ΔE is taken from XYZ):

====  =====  =====  =====  =====  =====  =====  =====  =====
size    257    513   1025   1537   1793   2049   3073   4097
ΔE     4.31   1.11  0.285  0.127  0.093  0.071  0.032  0.018
====  =====  =====  =====  =====  =====  =====  =====  =====

1793 is the smallest of these that passes; 2049 (= 2^11 + 1, odd so that D = 1 is the centre
node) leaves margin and still passes with a 100x lower floor (0.090 at floor 1e-6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import colorspaces, spectra

__all__ = [
    "DEFAULT_SIZE",
    "DEFAULT_BETA_MAX",
    "T_MIN",
    "T_MAX",
    "D_MARGIN",
    "CHANNEL_FLOOR",
    "EFFECTS",
    "d_range",
    "DopplerLUT",
    "build_lut",
]

#: Table size per basis: smallest nice size with ΔE2000 < 0.1 (see the module docstring).
#: Odd, so that the grid is symmetric in ln D with D = 1 exactly on the centre node.
DEFAULT_SIZE = 2049
#: Largest supported speed |β|.
DEFAULT_BETA_MAX = 0.9999
#: Supported basis temperatures (K).
T_MIN = 1000.0
T_MAX = 40000.0
#: Relative safety margin on the D range: D_max = 1.01 γ(1+β), D_min = 1 / D_max.
D_MARGIN = 1.01
#: A channel with X_c(1) <= CHANNEL_FLOOR · Y(1) is "flagged" (module docstring).
CHANNEL_FLOOR = 0.05
#: Effect selections accepted by :meth:`DopplerLUT.apply`.
EFFECTS = ("geometry", "doppler", "all")


def d_range(beta_max: float = DEFAULT_BETA_MAX) -> tuple[float, float]:
    """Range of the Doppler factor D for speeds up to ``beta_max``, with a safety margin.

    .. math::

        D = \\gamma (1 - \\beta \\cos\\theta) \\in [\\gamma(1-\\beta),\\, \\gamma(1+\\beta)],
        \\qquad \\gamma(1+\\beta) = \\sqrt{(1+\\beta)/(1-\\beta)} = 1/(\\gamma(1-\\beta)),

    widened by the factor :data:`D_MARGIN` (1 %) at each end.  The range is symmetric in
    :math:`\\ln D`: ``d_min * d_max == 1``.

    Parameters
    ----------
    beta_max : float
        Largest speed, 0 < beta_max < 1.

    Returns
    -------
    d_min, d_max : float
        For the default 0.9999: (0.0070012, 142.83); without the margin (0.0070711, 141.42).

    Raises
    ------
    ValueError
        If ``beta_max`` is not a finite number in (0, 1).
    """
    b = float(beta_max)
    if not (0.0 < b < 1.0):  # also rejects NaN
        raise ValueError(f"beta_max must be in (0, 1), got {beta_max!r}")
    d_max = math.sqrt((1.0 + b) / (1.0 - b)) * D_MARGIN
    return 1.0 / d_max, d_max


@dataclass(frozen=True, eq=False)
class DopplerLUT:
    """Doppler–searchlight table for a Planck basis; build it with :func:`build_lut`.

    Grid: ``log_d[k] = log_d_step * (k - center_index)``, k = 0 … size-1 (natural log),
    so ``log_d[center_index] == 0.0`` exactly (D = 1 is a node) and ``log_d[0] = ln d_min``.

    Attributes
    ----------
    temperatures : numpy.ndarray
        (n_basis,) basis temperatures :math:`T_j` in K, in channel order.
    working_space : str
        Blender working space of every RGB value.
    beta_max : float
        The largest speed the grid covers.
    log_d : numpy.ndarray
        (size,) the uniform ln D grid.
    log_d_step : float
        Its step h; ``log_d[k] == h * (k - center_index)``.
    ratio : numpy.ndarray
        (n_basis, size, 3) R: :math:`X_j(D)/X_j(1)` per channel, or the luminance ratio
        :math:`Y_j(D)/Y_j(1)` in flagged channels.  Exactly 1 at ``center_index``.
    cross : numpy.ndarray
        (n_basis, size, 3) Q: :math:`(X_c(D) - \\rho X_c(1))/Y(1)` in flagged channels,
        exactly 0 elsewhere and at ``center_index``.
    flagged : numpy.ndarray
        (n_basis, 3) bool, :math:`X_{j,c}(1) \\le` ``channel_floor`` :math:`\\cdot Y_j(1)`.
    rest_rgb : numpy.ndarray
        (n_basis, 3) :math:`X_j(1)`, absolute (W·sr⁻¹·m⁻², see :func:`.spectra.planck_xyz`).
    luminance : numpy.ndarray
        (3,) luminance weights w of the working space, :math:`Y(c) = w \\cdot c`.
    channel_floor : float
        The ε of the flagging rule.

    All arrays are read-only.
    """

    temperatures: np.ndarray
    working_space: str
    beta_max: float
    log_d: np.ndarray
    log_d_step: float
    ratio: np.ndarray
    cross: np.ndarray
    flagged: np.ndarray
    rest_rgb: np.ndarray
    luminance: np.ndarray
    channel_floor: float

    # --- grid ---------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Number of grid nodes per basis."""
        return self.log_d.shape[0]

    @property
    def n_basis(self) -> int:
        """Number of basis temperatures."""
        return self.temperatures.shape[0]

    @property
    def center_index(self) -> int:
        """Index k0 of the node D = 1: ``(size - 1) // 2``."""
        return (self.size - 1) // 2

    @property
    def d_min(self) -> float:
        """Smallest tabulated D (= exp(log_d[0])); smaller D is clamped to it."""
        return math.exp(self.log_d[0])

    @property
    def d_max(self) -> float:
        """Largest tabulated D (= exp(log_d[-1])); larger D is clamped to it."""
        return math.exp(self.log_d[-1])

    # --- interpolation ------------------------------------------------------------------
    def _position(self, d):
        """Fractional grid index u of D, clamped to [0, size-1]; NaN → mask, u = 0."""
        d = np.asarray(d, dtype=np.float64)
        nan = np.isnan(d)
        # Clamp before the log: D outside [d_min, d_max] (including D <= 0 and ±inf) takes the
        # end value; no log(0) warning.
        dc = np.clip(np.where(nan, 1.0, d), self.d_min, self.d_max)
        # u = ln D / h + k0: exactly k0 at D = 1, so the identity is exact.
        u = np.clip(np.log(dc) / self.log_d_step + self.center_index, 0.0, self.size - 1)
        i0 = np.minimum(np.floor(u).astype(np.intp), self.size - 2)
        return i0, u - i0, nan

    @staticmethod
    def _interp(table, i0, f, nan):
        """Linear interpolation of table (size, 3) at (i0, f); NaN where ``nan``."""
        f = f[..., None]
        out = table[i0] * (1.0 - f) + table[i0 + 1] * f
        out[nan] = np.nan
        return out

    def _basis(self, j) -> int:
        j = int(j)
        if not 0 <= j < self.n_basis:
            raise IndexError(f"basis index {j} out of range for {self.n_basis} basis channels")
        return j

    def lookup(self, d, j: int) -> np.ndarray:
        """Interpolated multiplier R_j(D) (:attr:`ratio`), linear in ln D.

        Parameters
        ----------
        d : array_like
            Doppler factor(s) D, any shape.  D outside [``d_min``, ``d_max``] (including
            D ≤ 0 and ±inf) is **clamped** to the nearest end, like a texture with extension
            EXTEND; such D only occurs above ``beta_max``.  NaN gives NaN.
        j : int
            Basis index.

        Returns
        -------
        numpy.ndarray
            Shape ``np.shape(d) + (3,)``.  Exactly 1 at D = 1.

        Raises
        ------
        IndexError
            If ``j`` is not in [0, n_basis).
        """
        j = self._basis(j)
        return self._interp(self.ratio[j], *self._position(d))

    def lookup_cross(self, d, j: int) -> np.ndarray:
        """Interpolated cross term Q_j(D) (:attr:`cross`); as :meth:`lookup` otherwise."""
        j = self._basis(j)
        return self._interp(self.cross[j], *self._position(d))

    def apply(self, channels, d, effects: str = "all") -> np.ndarray:
        """Combine the per-basis captured images into the observed image.

        .. math::

            c' = \\sum_j c_j \\odot R_j(D) + (w \\cdot c_j)\\, Q_j(D)
            \\quad \\big(= \\textstyle\\sum_j c_j \\odot X_j(D)/X_j(1)
            \\text{ where no channel is flagged}\\big)

        Parameters
        ----------
        channels : array_like
            (n_basis, ..., 3) per-basis linear RGB in the LUT's working space.
        d : array_like
            Doppler factor per pixel, shape broadcastable to ``channels.shape[1:-1]``.
            Clamped to the table's range as in :meth:`lookup`; NaN gives NaN pixels (except
            for ``'geometry'``, which ignores D).
        effects : {'all', 'doppler', 'geometry'}
            ``'all'``: Doppler shift and searchlight (the physical image).
            ``'doppler'``: wavelength shift only, :math:`L_{obs}(\\lambda) =
            L_{rest}(\\lambda/D)`, which for Planck is :math:`D^5\\,\\mathrm{Planck}(T/D)`:
            the ``'all'`` result times :math:`D^5` (with the clamped D).
            ``'geometry'``: no colour change, :math:`\\sum_j c_j` (aberration only).

        Returns
        -------
        numpy.ndarray
            Shape ``broadcast(channels.shape[1:-1], shape(d)) + (3,)``, float64.

        Raises
        ------
        ValueError
            Unknown ``effects``, or ``channels`` not of shape (n_basis, ..., 3).
        """
        if effects not in EFFECTS:
            raise ValueError(f"effects must be one of {EFFECTS}, got {effects!r}")
        c = np.asarray(channels, dtype=np.float64)
        if c.ndim < 2 or c.shape[0] != self.n_basis or c.shape[-1] != 3:
            raise ValueError(
                f"channels must have shape ({self.n_basis}, ..., 3), got {c.shape}"
            )
        if effects == "geometry":
            return c.sum(axis=0)
        i0, f, nan = self._position(d)
        out = 0.0
        for j in range(self.n_basis):  # n_basis is small; each term is vectorised over pixels
            r = self._interp(self.ratio[j], i0, f, nan)
            out = out + c[j] * r
            if self.flagged[j].any():
                q = self._interp(self.cross[j], i0, f, nan)
                out = out + (c[j] @ self.luminance)[..., None] * q
        out = np.asarray(out)
        if effects == "doppler":
            # D^5 with the same clamping as the table lookup (NaN stays NaN).
            dc = np.clip(np.asarray(d, dtype=np.float64), self.d_min, self.d_max)
            out = out * (dc**5)[..., None]
        return out

    # --- texture export -----------------------------------------------------------------
    def u_of_d(self, d) -> np.ndarray:
        """Horizontal texture coordinate of D in the image of :meth:`to_image_rows`.

        Pixel-centre convention: texel i (0-based) has its centre at u = (i + 0.5) / size and
        holds node ``log_d[i]``, so a bilinear lookup at

        .. math::

            u(D) = \\frac{k_0 + 0.5 + \\ln(D)/h}{\\mathrm{size}}
                 = \\mathtt{u\\_offset} + \\mathtt{u\\_scale} \\cdot \\ln D,
            \\qquad h = \\mathtt{log\\_d\\_step},\\; k_0 = \\mathtt{center\\_index},

        reproduces :meth:`lookup` (linear interpolation in ln D).  D is clamped to
        [``d_min``, ``d_max``] first (u ∈ [0.5/size, (size-0.5)/size]); NaN gives NaN.
        """
        d = np.asarray(d, dtype=np.float64)
        dc = np.clip(np.where(np.isnan(d), 1.0, d), self.d_min, self.d_max)
        u = self.u_offset + self.u_scale * np.log(dc)
        return np.where(np.isnan(d), np.nan, u)

    @property
    def u_scale(self) -> float:
        """1 / (h · size): the slope of :meth:`u_of_d` in ln D."""
        return 1.0 / (self.log_d_step * self.size)

    @property
    def u_offset(self) -> float:
        """(k0 + 0.5) / size: :meth:`u_of_d` at D = 1 (a texel centre)."""
        return (self.center_index + 0.5) / self.size

    @property
    def n_image_rows(self) -> int:
        """Rows of :meth:`to_image_rows`: 2 · n_basis."""
        return 2 * self.n_basis

    def v_of_row(self, row: int) -> float:
        """Vertical texture coordinate of an image row's centre: (row + 0.5) / n_image_rows."""
        return (row + 0.5) / self.n_image_rows

    def to_image_rows(self) -> np.ndarray:
        """The table as float32 image pixels, shape (2 · n_basis, size, 4), RGBA.

        Row j (0 ≤ j < n_basis) is :attr:`ratio` [j]; row n_basis + j is :attr:`cross` [j]
        (all zero for a basis without flagged channels: a node graph may skip it).  Alpha is 1
        so that no alpha association touches the colours.  Rows are in Blender's pixel order
        (row 0 at the bottom, ``image.pixels`` order), so row r is sampled at
        v = :meth:`v_of_row` (r) and texel column i at u = (i + 0.5)/size (:meth:`u_of_d`).
        Store it as a 32-bit float, non-colour image: values span ~1e-38 … 1e15, which
        overflows half floats.
        """
        rows = np.ones((self.n_image_rows, self.size, 4), dtype=np.float32)
        rows[: self.n_basis, :, :3] = self.ratio
        rows[self.n_basis :, :, :3] = self.cross
        return rows


def _check_temperatures(temperatures) -> np.ndarray:
    t = np.atleast_1d(np.asarray(temperatures, dtype=np.float64))
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"temperatures must be a non-empty 1-D sequence, got shape {t.shape}")
    if not np.all((t >= T_MIN) & (t <= T_MAX)):  # NaN fails the comparison too
        raise ValueError(
            f"basis temperatures must be in [{T_MIN:g}, {T_MAX:g}] K, got {t.tolist()!r}"
        )
    return t


def build_lut(
    temperatures,
    working_space: str = colorspaces.DEFAULT_WORKING_SPACE,
    size: int = DEFAULT_SIZE,
    beta_max: float = DEFAULT_BETA_MAX,
    channel_floor: float = CHANNEL_FLOOR,
) -> DopplerLUT:
    """Build the Doppler–searchlight LUT :math:`X_j(D) / X_j(1)` for a Planck basis.

    :math:`X_j(D)` = ``planck_rgb(T_j / D)`` at every node, integrated at 1 nm against the
    CIE 1931 CMFs in one vectorised pass (no loop over D); then R and Q by the rule of the
    module docstring.

    Parameters
    ----------
    temperatures : array_like
        Basis temperatures in K, scalar or 1-D, each in [1000, 40000].
    working_space : str
        Blender working space (:data:`.colorspaces.WORKING_SPACES`).
    size : int
        Grid nodes per basis, ≥ 3 (D = 1 must be a node besides the two ends).  Odd sizes give
        a grid symmetric in ln D; an even size adds one step above ``d_max``.
    beta_max : float
        Largest supported speed, in (0, 1).
    channel_floor : float
        ε of the flagging rule, ≥ 0 (0 flags only channels with X_c(1) < 0).

    Returns
    -------
    DopplerLUT

    Raises
    ------
    ValueError
        Temperatures outside [1000, 40000] K, NaN, empty or not 1-D; size < 3 or not an
        integer; ``beta_max`` not in (0, 1); unknown working space; negative or NaN
        ``channel_floor``.
    """
    t = _check_temperatures(temperatures)
    if isinstance(size, bool) or int(size) != size or size < 3:
        raise ValueError(f"size must be an integer >= 3, got {size!r}")
    size = int(size)
    if not channel_floor >= 0.0:
        raise ValueError(f"channel_floor must be >= 0, got {channel_floor!r}")
    m = colorspaces.xyz_to_rgb_matrix(working_space)
    w = colorspaces.luminance_weights(working_space)
    _, d_max = d_range(beta_max)

    k0 = (size - 1) // 2
    h = math.log(d_max) / k0
    log_d = h * (np.arange(size) - k0)  # log_d[k0] == 0.0 exactly

    # Observed temperatures T_j / D for every (j, node): Planck closure (docs/physics.md, public
    # physics check 6).
    t_obs = t[:, None] * np.exp(-log_d)[None, :]
    x = spectra.planck_xyz(t_obs) @ m.T  # (n, size, 3): X_j(D)
    rest = x[:, k0, :].copy()  # X_j(1), bit-identical to the centre column
    y = x @ w  # (n, size) Y_j(D)
    y1 = y[:, k0]

    flagged = rest <= channel_floor * y1[:, None]  # '<=': with ε = 0, X_c(1) = 0 is flagged
    rho = (y / y1[:, None])[..., None]  # luminance ratio, exactly 1 at k0
    safe_rest = np.where(flagged, 1.0, rest)
    ratio = np.where(flagged[:, None, :], rho, x / safe_rest[:, None, :])
    cross = np.where(
        flagged[:, None, :], (x - rho * rest[:, None, :]) / y1[:, None, None], 0.0
    )

    for a in (t, log_d, ratio, cross, flagged, rest, w):
        a.flags.writeable = False
    return DopplerLUT(
        temperatures=t,
        working_space=working_space,
        beta_max=float(beta_max),
        log_d=log_d,
        log_d_step=h,
        ratio=ratio,
        cross=cross,
        flagged=flagged,
        rest_rgb=rest,
        luminance=w,
        channel_floor=float(channel_floor),
    )
