# SPDX-License-Identifier: GPL-3.0-or-later
"""Blackbody spectra and their CIE 1931 tristimulus values.

Pure numpy; never imports bpy or colour-science.  The CIE 1931 2° colour matching functions
(CMFs) ship as ``data/cie1931_2deg.csv`` (360–830 nm at 1 nm, generated from colour-science
by ``tools/gen_cmf_table.py``).

Physics used by the rest of Starbow (docs/physics.md, "The physics model"): with the Doppler factor
:math:`D` (:math:`\\lambda_{obs} = D \\lambda_{rest}`) the searchlight transformation is

.. math::

    L_{\\lambda,obs}(\\lambda) = D^{-5} L_{\\lambda,rest}(\\lambda / D),

and Planck's law satisfies :math:`D^{-5} B_\\lambda(\\lambda/D, T) = B_\\lambda(\\lambda, T/D)`,
so a blackbody at :math:`T` is observed as a blackbody at :math:`T/D` (docs/physics.md, public
physics check 6).
"""

from __future__ import annotations

import functools
import io
import math
from importlib import resources

import numpy as np

__all__ = [
    "PLANCK_H",
    "SPEED_OF_LIGHT",
    "BOLTZMANN_K",
    "C1L",
    "C2",
    "WIEN_B",
    "STEFAN_BOLTZMANN",
    "CMF_STEP_M",
    "load_cmfs",
    "planck",
    "planck_xyz",
]

# Exact SI defining constants (2019 redefinition).
PLANCK_H = 6.62607015e-34  # J s
SPEED_OF_LIGHT = 299792458.0  # m / s
BOLTZMANN_K = 1.380649e-23  # J / K

#: First radiation constant for spectral radiance, 2 h c^2  (W m^2 sr^-1).
C1L = 2.0 * PLANCK_H * SPEED_OF_LIGHT**2
#: Second radiation constant, h c / k  (m K).
C2 = PLANCK_H * SPEED_OF_LIGHT / BOLTZMANN_K
#: Wien displacement constant (CODATA 2018), lambda_max T  (m K).  For tests and docs.
WIEN_B = 2.897771955e-3
#: Stefan–Boltzmann constant (CODATA 2018)  (W m^-2 K^-4).  For tests and docs.
STEFAN_BOLTZMANN = 5.670374419e-8

#: Wavelength step of the shipped CMF table, in metres (1 nm).
CMF_STEP_M = 1e-9

_LOG_C1L = math.log(C1L)
# exp(a) below e^-600 ≈ 2.6e-261 is returned as 0: products with the CMFs (≥ 4e-16) then never
# go subnormal, so not even an underflow flag is raised.
_LOG_TINY = -600.0
# Largest exponent evaluated; beyond it the radiance would overflow (only for λ ≲ 1e-62 m).
_LOG_HUGE = 700.0
# Temperatures per block in planck_xyz: (256, 471) float64 work arrays (~1 MB) stay in cache.
_XYZ_BLOCK = 256


@functools.lru_cache(maxsize=1)
def load_cmfs() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the CIE 1931 2° standard observer colour matching functions.

    Read once from the packaged ``data/cie1931_2deg.csv`` and cached; the returned arrays are
    read-only views shared by all callers.

    Returns
    -------
    wavelengths_nm, xbar, ybar, zbar : numpy.ndarray
        Shape (471,) each: 360, 361, ..., 830 nm and the dimensionless
        :math:`\\bar x(\\lambda), \\bar y(\\lambda), \\bar z(\\lambda)`.
    """
    text = resources.files(__package__).joinpath("data", "cie1931_2deg.csv").read_text("ascii")
    table = np.loadtxt(io.StringIO(text), delimiter=",", comments="#", skiprows=2)
    out = tuple(np.ascontiguousarray(table[:, i]) for i in range(4))
    for a in out:
        a.flags.writeable = False
    return out  # type: ignore[return-value]


@functools.lru_cache(maxsize=1)
def _cmf_matrix() -> tuple[np.ndarray, np.ndarray]:
    """C2/λ and ln(2hc²/λ⁵) on the CMF grid, shape (471,) each, and [x̄ ȳ z̄]·Δλ, (471, 3)."""
    wl_nm, x, y, z = load_cmfs()
    wl = wl_nm * 1e-9
    c2_over_l = C2 / wl
    log_pref = _LOG_C1L - 5.0 * np.log(wl)
    weights = np.stack([x, y, z], axis=1) * CMF_STEP_M
    for a in (c2_over_l, log_pref, weights):
        a.flags.writeable = False
    return c2_over_l, log_pref, weights


def _check_temperature(temperature) -> np.ndarray:
    t = np.asarray(temperature, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise ValueError("temperature must be finite (got NaN or inf)")
    if np.any(t <= 0.0):
        raise ValueError(f"temperature must be > 0 K (got min {t.min()!r})")
    return t


def _planck_from(c2_over_l, log_pref, inv_t) -> np.ndarray:
    """Planck radiance from broadcastable C2/λ, log(2hc²/λ⁵) and 1/T (no checks)."""
    x = c2_over_l * inv_t  # x = hc / (λ k T) > 0
    a = log_pref - x  # log of the Wien factor (2hc²/λ⁵) e^{-x}
    # Evaluate exp only where the result is representable; the rest is an exact 0 (far Wien
    # tail), so no underflow is ever raised, even under np.errstate(all="raise").
    tiny = a < _LOG_TINY
    wien = np.exp(np.clip(a, _LOG_TINY, _LOG_HUGE))
    # 1/(e^x - 1) = e^{-x} / (-expm1(-x)): no overflow for large x, no cancellation for small x.
    return np.where(tiny, 0.0, wien / -np.expm1(-x))


def planck(wavelength_m, temperature_K) -> np.ndarray:
    """Planck's law: spectral radiance of a blackbody per unit wavelength.

    .. math::

        B_\\lambda(\\lambda, T) = \\frac{2 h c^2}{\\lambda^5}
            \\frac{1}{e^{hc/(\\lambda k T)} - 1}
          = \\frac{2 h c^2}{\\lambda^5}\\, \\frac{e^{-x}}{-\\operatorname{expm1}(-x)},
        \\qquad x = \\frac{hc}{\\lambda k T},

    evaluated in the second form, with the prefactor folded into the exponent
    (:math:`\\exp(\\ln(2hc^2) - 5\\ln\\lambda - x)`): it cannot overflow for large :math:`x`
    and keeps full relative precision for small :math:`x` (Rayleigh–Jeans side).  Where the
    Wien factor :math:`(2hc^2/\\lambda^5) e^{-x}` is below :math:`e^{-600} \\approx 2.6 \\times
    10^{-261}` W·sr⁻¹·m⁻³ the result is an exact zero, so no numpy floating-point warning is
    raised (not even underflow) for temperatures from 10 K to 1e8 K at any wavelength above
    ~1e-60 m.  The relative rounding error is a few :math:`x \\epsilon` (1e-13 at x = 500):
    that is the condition number of Planck's law itself.

    Searchlight closure (docs/physics.md, public physics check 6): with
    :math:`L_{\\lambda,obs}(\\lambda) = D^{-5} L_{\\lambda,rest}(\\lambda / D)`,
    :math:`D^{-5} B_\\lambda(\\lambda/D, T) = B_\\lambda(\\lambda, T/D)`: Planck(T) seen with
    Doppler factor D is Planck(T/D).

    Parameters
    ----------
    wavelength_m : array_like
        Wavelength(s) in metres, finite and > 0.
    temperature_K : array_like
        Temperature(s) in kelvin, finite and > 0.  Broadcast against ``wavelength_m``.

    Returns
    -------
    numpy.ndarray
        :math:`B_\\lambda` in W·sr⁻¹·m⁻³ (per metre of wavelength), float64, of the
        broadcast shape.

    Raises
    ------
    ValueError
        If a temperature is ≤ 0, NaN or inf, or a wavelength is ≤ 0, NaN or inf.

    Examples
    --------
    >>> f"{float(planck(500e-9, 5500.0)):.5e}"  # W sr⁻¹ m⁻³
    '2.04744e+13'
    """
    wl = np.asarray(wavelength_m, dtype=np.float64)
    if not np.all(np.isfinite(wl)):
        raise ValueError("wavelength must be finite (got NaN or inf)")
    if np.any(wl <= 0.0):
        raise ValueError(f"wavelength must be > 0 m (got min {wl.min()!r})")
    t = _check_temperature(temperature_K)
    wl, t = np.broadcast_arrays(wl, t)
    b = _planck_from(C2 / wl, _LOG_C1L - 5.0 * np.log(wl), 1.0 / t)
    return b.reshape(np.shape(wl))


def planck_xyz(temperature_K) -> np.ndarray:
    """CIE 1931 XYZ tristimulus values of a Planck spectrum, absolute scale.

    .. math::

        X = \\sum_{\\lambda = 360\\,nm}^{830\\,nm} B_\\lambda(\\lambda, T)\\, \\bar x(\\lambda)
        \\, \\Delta\\lambda, \\quad \\Delta\\lambda = 1\\ \\mathrm{nm} = 10^{-9}\\ \\mathrm{m},

    and likewise :math:`Y` with :math:`\\bar y`, :math:`Z` with :math:`\\bar z`.  No
    normalisation and no 683 lm/W factor: the result is radiance weighted by the dimensionless
    CMFs, in W·sr⁻¹·m⁻².  So ``planck_xyz(T / D)`` is directly the observed colour of a
    blackbody at rest temperature T seen with Doppler factor D (searchlight included), and the
    ratio of two results is a physical brightness ratio.

    Parameters
    ----------
    temperature_K : array_like
        Temperature(s) in kelvin, any shape, finite and > 0.

    Returns
    -------
    numpy.ndarray
        Shape ``np.shape(temperature_K) + (3,)``, float64.

    Raises
    ------
    ValueError
        If a temperature is ≤ 0, NaN or inf.
    """
    t = _check_temperature(temperature_K)
    inv_t = (1.0 / t).reshape(-1)
    out = np.empty((inv_t.size, 3))
    _integrate_xyz(inv_t, out)
    return out.reshape(t.shape + (3,))


def _integrate_xyz(inv_t: np.ndarray, out: np.ndarray) -> None:
    """out[i] = Σ_λ B(λ, 1/inv_t[i]) [x̄ ȳ z̄](λ) Δλ, with the arithmetic of :func:`planck`.

    Blocked so that the (block, 471) work arrays stay in cache, with in-place ufuncs: this is
    the hot loop of building a Doppler LUT (thousands of temperatures), about 3x faster than
    the plain broadcast expression.  Each block is one set of array operations and one matrix
    product; there is no per-temperature Python loop.
    """
    c2_over_l, log_pref, weights = _cmf_matrix()
    n_wl = c2_over_l.size
    bs = min(_XYZ_BLOCK, max(inv_t.size, 1))
    x = np.empty((bs, n_wl))
    b = np.empty((bs, n_wl))
    tiny = np.empty((bs, n_wl), dtype=bool)
    for start in range(0, inv_t.size, bs):
        iv = inv_t[start : start + bs, None]
        n = iv.shape[0]
        xx, bb, tt = x[:n], b[:n], tiny[:n]
        np.multiply(c2_over_l, iv, out=xx)  # x = hc / (λ k T)
        np.subtract(log_pref, xx, out=bb)  # ln(2hc²/λ⁵) - x
        np.less(bb, _LOG_TINY, out=tt)
        np.maximum(bb, _LOG_TINY, out=bb)  # (λ grid is fixed: no overflow side)
        np.exp(bb, out=bb)
        np.negative(xx, out=xx)
        np.expm1(xx, out=xx)
        np.divide(bb, xx, out=bb)  # = -B: expm1(-x) < 0; the sign is undone below
        bb[tt] = 0.0
        np.matmul(bb, weights, out=out[start : start + n])
    np.negative(out, out=out)
