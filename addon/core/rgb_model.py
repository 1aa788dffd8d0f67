# SPDX-License-Identifier: GPL-3.0-or-later
"""Doppler colour of RGB content: a plausible spectrum per RGB (docs/physics.md, "The spectral model and where it approximates").

Pure numpy; never imports bpy or colour-science.  The table ships as
``data/rgb_jakob2019_<space>.npy`` (+ ``.json``), generated from colour-science by
``tools/gen_rgb_tables.py``.

Two models for default-basis content
------------------------------------
Content without a temperature (textures, HDRIs, RGB emission and lights) is captured in the
default basis j (Planck at :math:`T_0` = 6504 K).  Its rest spectrum is unknown.

``'tint'`` (:mod:`.lut`, unchanged): the spectrum is "Planck(:math:`T_0`) times a per-channel
constant", so :math:`c' = c \\odot X(D)/X(1)`: the illuminant's colour shifts, the surface's hue
never does.

``'spectral'``: the colour is read as a reflectance :math:`\\rho(\\lambda)` lit by
Planck(:math:`T_0`) and :math:`\\rho` is upsampled with the sigmoid-polynomial model of Jakob &
Hanika [1]_ (as colour-science's ``colour.recovery.find_coefficients_Jakob2019`` fits it)

.. math::  \\rho(\\lambda) = S(c_0 \\lambda^2 + c_1 \\lambda + c_2), \\quad
           S(x) = \\tfrac12 + \\frac{x}{2\\sqrt{1 + x^2}},

then shifted exactly, with the searchlight law of the Planck bases,
:math:`L_{obs}(\\lambda) = D^{-5} \\rho(\\lambda/D) B(\\lambda/D, T_0) = \\rho(\\lambda/D)
B(\\lambda, T_0/D)`, and integrated against the CIE 1931 CMFs.  RGB has no brightness scale for
a reflectance; as pbrt-v4 does for unbounded RGB [2]_, the spectrum is fitted at maximum
component 0.5 and scaled.  With the illuminant's unit-luminance rest colour
:math:`u = X(1)/Y(X(1))`, the reflectance RGB :math:`q = c \\oslash u`, its amount
:math:`S = \\sum_c \\max(q_c, 0)` and chromaticity :math:`k = \\max(q, 0)/S`, the output is

.. math::  c' = c \\odot \\frac{X(D)}{X(1)} + S\\, \\rho_Y(D)\\, \\Delta(k, D),
           \\qquad \\rho_Y(D) = \\frac{Y(T_0/D)}{Y(T_0)},

where :math:`\\Delta` (the table) is the spectral model's departure from the tint model per
unit amount and unit luminance ratio.  By construction :math:`\\Delta(k, 1) = 0` (stored as
exact zeros: **the identity at D = 1 is exact**, for every content, in or out of gamut) and
:math:`\\Delta(\\text{white}, D) = 0` (the constant reflectance: **white under the default
illuminant is exactly the default Planck basis**).  The tint term uses the Planck basis's own
LUT (:class:`.lut.DopplerLUT`, including its flagged-channel rule), so ``'tint'`` is the
spectral model with :math:`\\Delta \\equiv 0`.  Colours outside the reflectance gamut
(negative q) are clipped to the triangle for :math:`\\Delta` only; the tint term carries them.

Extrapolation: the sigmoid is fitted on 360–830 nm; outside that range the reflectance is
extended as a constant, :math:`\\rho(\\lambda) = \\rho(\\text{clip}(\\lambda, 360, 830))` (the
standard assumption for spectral data beyond its range: colour-science's default
``'Constant'`` extrapolator), rather than by the fitted quadratic, which often turns back up
beyond the range (a red's reflectance rising again in the ultraviolet: a receding red panel
turned a vivid blue).  The table is :math:`\\rho(\\text{clip}(\\lambda/D, 360, 830))\\,
B(\\lambda, T_0/D)` integrated.  Outside :math:`0.43 < D < 2.3` (360/830 and 830/360) the
visible window sees only the extension: blueshifted that far, every colour is the grey
:math:`\\rho(830\\,\\text{nm})` (its near-infrared reflectance) under the hotter illuminant
Planck(:math:`T_0/D`); redshifted, the grey :math:`\\rho(360\\,\\text{nm})` under the cooler
one.  Nothing in RGB constrains the reflectance there; every RGB model guesses.

Table and accuracy
------------------
:math:`\\Delta` on 43 × 43 chromaticity nodes :math:`k_r = i/42, k_g = j/42` (white is a
node) × 65 nodes uniform in :math:`t = \\tanh(\\ln D / a)`, a = 1.5, up to the Planck LUT's
:math:`D_{max}` (dense where the visible window slides over the reflectance), float32,
(65, 43, 43, 3), 1.4 MB per working space.  The node counts are read from the table's shape
(:attr:`RGBTable.n_chroma`, :attr:`RGBTable.n_d`).  Interpolation: bilinear in (k_r, k_g),
linear in t; D outside the range is clamped.  Accuracy against colour-science's own recovery
and exact shift is stated in ``tests/test_rgb_model.py`` and measured by
``benchmarks/rgb_table_fit.py`` (CIE ΔE2000, judged relative to a white reflector at the same
D): its error is interpolation error, largest near the gamut's edges and vertices, where
:math:`\\Delta` changes steeply with chromaticity.

References
----------
.. [1] W. Jakob and J. Hanika, "A Low-Dimensional Function Space for Efficient Spectral
   Upsampling", Computer Graphics Forum 38(2), 147-155 (2019), doi:10.1111/cgf.13626.
.. [2] M. Pharr, W. Jakob and G. Humphreys, "Physically Based Rendering", 4th ed., §4.6.6
   (``RGBUnboundedSpectrum``: scale = 2 max(r, g, b)), MIT Press (2023).
"""

from __future__ import annotations

import functools
import io
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from . import colorspaces, lut

__all__ = [
    "MODELS",
    "DEFAULT_MODEL",
    "SHIPPED_SPACES",
    "RGBTable",
    "table_file_stem",
    "load_table",
    "spectral_term",
    "apply",
]

#: The two models for default-basis content.
MODELS = ("tint", "spectral")
#: Working spaces whose table ships in ``data/``.
SHIPPED_SPACES = ("Linear Rec.709", "Linear Rec.2020", "ACEScg")
#: The model used unless chosen otherwise (``benchmarks/rgb_accuracy.py``).
DEFAULT_MODEL = "spectral"


def table_file_stem(working_space: str) -> str:
    """File name stem of a working space's table, e.g. ``'rgb_jakob2019_rec709'``.

    >>> table_file_stem("Linear Rec.2020")
    'rgb_jakob2019_rec2020'
    """
    if working_space not in colorspaces.WORKING_SPACES:
        raise ValueError(
            f"unknown working space {working_space!r}; supported: "
            f"{', '.join(map(repr, colorspaces.WORKING_SPACES))}"
        )
    s = working_space.lower().replace("linear ", "").replace(".", "").replace(" ", "")
    return "rgb_jakob2019_" + s


@dataclass(frozen=True, eq=False)
class RGBTable:
    """The spectral model's table :math:`\\Delta(k_r, k_g, D)`; load it with :func:`load_table`.

    Attributes
    ----------
    delta : numpy.ndarray
        (n_d, n_chroma, n_chroma, 3) float32, read-only; ``delta[m, i, j]`` at ln D =
        ``log_d[m]``, k_r = i/(n_chroma-1), k_g = j/(n_chroma-1).  Exactly 0 at the centre
        node (D = 1) and at white.
    log_d : numpy.ndarray
        (n_d,) ln D at the nodes: uniform in t = tanh(ln D / ``warp``), ``log_d[centre] == 0``.
    warp, t_max : float
        The D axis: node m at t = t_max (m - centre) / centre.
    temperature : float
        :math:`T_0` of the illuminant the reflectances were fitted under (K).
    working_space : str
        Working space of c and of :math:`\\Delta`.
    rest_white : numpy.ndarray
        (3,) :math:`u = X(1)/Y(X(1))`, the illuminant's rest colour at unit luminance.
    """

    delta: np.ndarray
    log_d: np.ndarray
    warp: float
    t_max: float
    temperature: float
    working_space: str
    rest_white: np.ndarray

    @property
    def n_chroma(self) -> int:
        """Chromaticity nodes per axis."""
        return self.delta.shape[1]

    @property
    def n_d(self) -> int:
        """Nodes on the D axis."""
        return self.delta.shape[0]

    @property
    def center_index(self) -> int:
        """Index of the node D = 1."""
        return (self.n_d - 1) // 2

    def d_position(self, d) -> np.ndarray:
        """Fractional node index of D (linear in t), clamped to [0, n_d - 1]; NaN stays NaN.

        Exactly ``center_index`` at D = 1.  D ≤ 0 takes the smallest node.
        """
        d = np.asarray(d, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.tanh(np.log(np.maximum(d, 1e-300)) / self.warp)
        u = t / self.t_max * self.center_index + self.center_index
        return np.where(np.isnan(d), np.nan, np.clip(u, 0.0, self.n_d - 1))

    def lookup(self, k, d) -> np.ndarray:
        """Interpolated :math:`\\Delta(k, D)`: bilinear in (k_r, k_g), linear in t.

        Parameters
        ----------
        k : array_like
            (..., 3) chromaticities (components ≥ 0, summing to 1; only k_r and k_g are read,
            clamped to [0, 1]).
        d : array_like
            Doppler factors, broadcastable to ``k.shape[:-1]``; NaN gives NaN.

        Returns
        -------
        numpy.ndarray
            (..., 3) float64.
        """
        k = np.asarray(k, dtype=np.float64)
        n = self.n_chroma
        shape = np.broadcast_shapes(k.shape[:-1], np.shape(d))
        x = np.broadcast_to(np.clip(k[..., 0], 0.0, 1.0) * (n - 1), shape)
        y = np.broadcast_to(np.clip(k[..., 1], 0.0, 1.0) * (n - 1), shape)
        u = np.broadcast_to(self.d_position(d), shape)
        nan = np.isnan(u) | np.isnan(x) | np.isnan(y)
        x, y, u = (np.where(nan, 0.0, a) for a in (x, y, u))
        i0 = np.minimum(np.floor(x).astype(np.intp), n - 2)
        j0 = np.minimum(np.floor(y).astype(np.intp), n - 2)
        m0 = np.minimum(np.floor(u).astype(np.intp), self.n_d - 2)
        fx, fy, fu = (x - i0)[..., None], (y - j0)[..., None], (u - m0)[..., None]
        out = 0.0
        for dm, wu in ((0, 1.0 - fu), (1, fu)):
            for di, wx in ((0, 1.0 - fx), (1, fx)):
                for dj, wy in ((0, 1.0 - fy), (1, fy)):
                    out = out + wu * wx * wy * self.delta[m0 + dm, i0 + di, j0 + dj]
        out = np.array(out, dtype=np.float64)
        out[nan] = np.nan
        return out


@functools.lru_cache(maxsize=None)
def load_table(working_space: str = colorspaces.DEFAULT_WORKING_SPACE) -> RGBTable:
    """Load (once, cached) the shipped table of a working space.

    Every working space has one (:data:`SHIPPED_SPACES`).

    Raises
    ------
    ValueError
        Unknown working space, or no table shipped for it.
    """
    stem = table_file_stem(working_space)
    data = resources.files(__package__).joinpath("data")
    if not data.joinpath(f"{stem}.npy").is_file():
        raise ValueError(f"no spectral RGB table is shipped for {working_space!r} (generate it "
                         f"with tools/gen_rgb_tables.py); use the 'tint' model")
    meta = json.loads(data.joinpath(f"{stem}.json").read_text("ascii"))
    delta = np.load(io.BytesIO(data.joinpath(f"{stem}.npy").read_bytes()))
    n_d = delta.shape[0]
    k0 = (n_d - 1) // 2
    warp, t_max = float(meta["warp"]), float(meta["t_max"])
    log_d = warp * np.arctanh(t_max * (np.arange(n_d) - k0) / k0)
    log_d[k0] = 0.0
    x1 = colorspaces.planck_rgb(float(meta["temperature"]), working_space)
    u = x1 / float(colorspaces.luminance_weights(working_space) @ x1)
    for a in (delta, log_d, u):
        a.flags.writeable = False
    return RGBTable(delta=delta, log_d=log_d, warp=warp, t_max=t_max,
                    temperature=float(meta["temperature"]), working_space=working_space,
                    rest_white=u)


def _check(planck_lut: lut.DopplerLUT, j: int, table: RGBTable | None) -> RGBTable:
    table = load_table(planck_lut.working_space) if table is None else table
    if table.working_space != planck_lut.working_space:
        raise ValueError(f"RGB table is for {table.working_space!r}, the LUT for "
                         f"{planck_lut.working_space!r}")
    t = float(planck_lut.temperatures[int(j)])
    if abs(t - table.temperature) > 0.5:
        raise ValueError(f"the spectral RGB model needs the default temperature "
                         f"{table.temperature:g} K (its table's illuminant), got {t:g} K")
    return table


def _tint(planck_lut: lut.DopplerLUT, c: np.ndarray, d, j: int) -> np.ndarray:
    """c ⊙ R_j(D) + (w·c) Q_j(D): the Planck LUT's term of one basis (:meth:`.lut.DopplerLUT.apply`)."""
    out = c * planck_lut.lookup(d, j)
    if planck_lut.flagged[j].any():
        out = out + (c @ planck_lut.luminance)[..., None] * planck_lut.lookup_cross(d, j)
    return out


def spectral_term(channel, d, planck_lut: lut.DopplerLUT, j: int,
                  table: RGBTable | None = None) -> np.ndarray:
    """What the spectral model adds to the tint model: :math:`S\\, \\rho_Y(D)\\, \\Delta(k, D)`.

    Parameters
    ----------
    channel : array_like
        (..., 3) default-basis RGB in the LUT's working space.
    d : array_like
        Doppler factors, broadcastable to ``channel.shape[:-1]``.
    planck_lut : DopplerLUT
        The Planck LUT; basis ``j`` must be at the table's temperature (6504 K).
    j : int
        Index of the default basis in ``planck_lut``.
    table : RGBTable, optional
        Defaults to :func:`load_table` of the LUT's working space.

    Returns
    -------
    numpy.ndarray
        (..., 3); exactly 0 at D = 1, for white, and where :math:`S \\le 0`.

    Raises
    ------
    ValueError
        Working spaces differ, or basis ``j`` is not at the table's temperature.
    """
    table = _check(planck_lut, j, table)
    c = np.asarray(channel, dtype=np.float64)
    q = np.maximum(c / table.rest_white, 0.0)
    s = q.sum(axis=-1)
    ok = s > 0.0
    k = np.where(ok[..., None], q / np.where(ok, s, 1.0)[..., None], 1.0 / 3.0)
    rho_y = _tint(planck_lut, np.asarray(table.rest_white), d, j) @ planck_lut.luminance
    return np.where(ok, s, 0.0)[..., None] * rho_y[..., None] * table.lookup(k, d)


def apply(channel, d, planck_lut: lut.DopplerLUT, j: int, model: str = DEFAULT_MODEL,
          effects: str = "all", table: RGBTable | None = None) -> np.ndarray:
    """Observed RGB of default-basis content under the chosen model.

    ``'tint'`` gives exactly basis j's term of :meth:`.lut.DopplerLUT.apply`; ``'spectral'``
    adds :func:`spectral_term`.  ``effects`` as in :meth:`.lut.DopplerLUT.apply`:
    ``'doppler'`` multiplies by :math:`D^5` (D clamped to the LUT's range), ``'geometry'``
    returns the content unchanged.

    Examples
    --------
    >>> planck = lut.build_lut([6504.0])
    >>> red = np.array([0.8, 0.05, 0.02])
    >>> bool(np.array_equal(apply(red, 1.0, planck, 0), red))  # D = 1: the identity
    True
    >>> white = 0.5 * planck.rest_rgb[0] / planck.rest_rgb[0, 1]
    >>> bool(np.allclose(apply(white, 0.7, planck, 0), apply(white, 0.7, planck, 0, "tint"),
    ...                  rtol=1e-6))
    True
    >>> r, g, b = apply(red, 0.8, planck, 0) / apply(red, 0.8, planck, 0, "tint")
    >>> bool(g > r)  # blueshift: the red surface turns toward orange/yellow
    True

    Raises
    ------
    ValueError
        Unknown model or effects; as :func:`spectral_term`.
    """
    if model not in MODELS:
        raise ValueError(f"rgb model must be one of {MODELS}, got {model!r}")
    if effects not in lut.EFFECTS:
        raise ValueError(f"effects must be one of {lut.EFFECTS}, got {effects!r}")
    c = np.asarray(channel, dtype=np.float64)
    if c.ndim == 0 or c.shape[-1] != 3:
        raise ValueError(f"channel must have shape (..., 3), got {c.shape}")
    if effects == "geometry":
        return c.copy()
    out = _tint(planck_lut, c, d, int(j))
    if model == "spectral":
        out = out + spectral_term(c, d, planck_lut, int(j), table)
    if effects == "doppler":
        dc = np.clip(np.asarray(d, dtype=np.float64), planck_lut.d_min, planck_lut.d_max)
        out = out * (dc**5)[..., None]
    return out
