"""Tests for starbow.addon.core.spectra: CMF table, Planck's law, Planck XYZ."""

from __future__ import annotations

import decimal
import math
import warnings

import colour
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import spectra

CMFS_NAME = "CIE 1931 2 Degree Standard Observer"

# The 2019 SI defines h, c and k exactly; σ and Wien's b follow from them (computed below in
# 50-digit arithmetic), so no constants table (scipy.constants) is needed.
H, C, K = decimal.Decimal("6.62607015e-34"), decimal.Decimal(299792458), decimal.Decimal(
    "1.380649e-23")


def _si_derived():
    """(σ, b) from h, c, k: σ = 2π⁵k⁴/(15h³c²); b = hc/(k x), x = 5(1 − e^−x) (x ≈ 4.965)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        pi = decimal.Decimal("3.14159265358979323846264338327950288419716939937511")
        sigma = 2 * pi**5 * K**4 / (15 * H**3 * C**2)
        x = decimal.Decimal(5)
        for _ in range(200):  # a contraction with factor 5e^-x ≈ 0.035
            x = 5 * (1 - (-x).exp())
        return float(sigma), float(H * C / (K * x))


SIGMA_SI, WIEN_SI = _si_derived()


def _trapezoid(y, x):
    """∫ y dx by the trapezoidal rule (numpy 2 removed ``trapz``; ``trapezoid`` is new in 2.0)."""
    y, x = np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _argmax_log(f, lo, hi, tol=1e-13):
    """The maximiser of a unimodal f on [lo, hi] by golden-section search (to ``tol``)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def _peak_wavelength(t: float) -> float:
    """The wavelength where ``spectra.planck(·, t)`` peaks, found numerically in ln λ."""
    u = _argmax_log(lambda u: float(np.log(spectra.planck(math.exp(u), t))),
                    math.log(0.3 * spectra.WIEN_B / t), math.log(3 * spectra.WIEN_B / t))
    return math.exp(u)


# --- CMF table ------------------------------------------------------------------------------
def test_cmf_table_equals_colour_science():
    wl, x, y, z = spectra.load_cmfs()
    ref = colour.MSDS_CMFS[CMFS_NAME].copy().align(colour.SpectralShape(360, 830, 1))
    np.testing.assert_array_equal(wl, np.arange(360, 831))
    assert wl.shape == x.shape == y.shape == z.shape == (471,)
    np.testing.assert_allclose(np.stack([x, y, z], 1), ref.values, rtol=0, atol=1e-9)
    # Written with repr(): the round trip is exact, except colour's 1e-22 interpolation residue
    # of z̄ at 650-652 nm, shipped as exact zeros (never negative).
    ours = np.stack([x, y, z], 1)
    residue = np.abs(ref.values) < 1e-15
    assert residue.sum() - (ref.values == 0).sum() == 3
    np.testing.assert_array_equal(ours[~residue], ref.values[~residue])
    assert np.all(ours[residue] == 0.0) and np.all(ours >= 0.0)
    assert y[555 - 360] == pytest.approx(1.0, abs=1e-3)


def test_cmf_table_is_cached_and_read_only():
    a = spectra.load_cmfs()
    assert spectra.load_cmfs() is a
    with pytest.raises(ValueError):
        a[1][0] = 1.0


# --- constants --------------------------------------------------------------------------------
def test_constants_match_codata():
    h, c, k = float(H), float(C), float(K)
    assert spectra.C1L == pytest.approx(2 * h * c**2, rel=1e-15)
    assert spectra.C2 == pytest.approx(h * c / k, rel=1e-15)
    assert spectra.C2 == pytest.approx(1.438776877e-2, rel=1e-9)  # CODATA 2018
    assert spectra.WIEN_B == pytest.approx(WIEN_SI, rel=1e-9)
    assert spectra.WIEN_B == pytest.approx(2.897771955e-3, rel=1e-10)  # CODATA 2018
    assert spectra.STEFAN_BOLTZMANN == pytest.approx(SIGMA_SI, rel=1e-9)
    assert spectra.STEFAN_BOLTZMANN == pytest.approx(5.670374419e-8, rel=1e-10)  # CODATA 2018


# --- Planck's law -------------------------------------------------------------------------------
def _planck_decimal(wl: float, t: float) -> float:
    """Textbook Planck's law, 2hc²/λ⁵ / (e^{hc/λkT} - 1), in 50-digit decimal arithmetic."""
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        ctx.Emax = 10**9  # e^{1.4e7} at 0.1 nm and 10 K
        h, c, k = H, C, K
        lam, tt = decimal.Decimal(wl), decimal.Decimal(t)
        x = h * c / (lam * k * tt)
        return float(2 * h * c**2 / lam**5 / (x.exp() - 1))


@pytest.mark.parametrize("t", [10.0, 300.0, 1000.0, 5772.0, 40000.0, 1e6, 1e8])
@pytest.mark.parametrize("wl", [1e-10, 360e-9, 555e-9, 830e-9, 1e-5, 1e-3, 1.0])
def test_planck_matches_textbook_high_precision(wl, t):
    ref = _planck_decimal(wl, t)
    got = float(spectra.planck(wl, t))
    if ref < 1e-255:  # below e^-600: returned as an exact zero by design
        assert got == 0.0 or got == pytest.approx(ref, rel=1e-12)
    else:
        assert got == pytest.approx(ref, rel=1e-12)


def test_planck_matches_colour_science_planck_law():
    wl = np.linspace(300e-9, 2000e-9, 300)
    t = np.array([1000.0, 3000.0, 6500.0, 40000.0])
    ref = colour.colorimetry.planck_law(wl, t, c1=np.pi * spectra.C1L, c2=spectra.C2)  # (wl, t)
    np.testing.assert_allclose(spectra.planck(wl[:, None], t[None, :]), ref, rtol=1e-12)


def test_planck_known_value():
    # colour-science's docstring value at 500 nm, 5500 K (its c2 = 0.014388 is ITS-90's; the
    # exact-SI c2 differs by 1.6e-5 relative, hence the tolerance).
    assert float(spectra.planck(500e-9, 5500.0)) == pytest.approx(20472701909806.5, rel=2e-4)


def test_planck_no_warnings_10k_to_1e8k():
    wl = np.geomspace(1e-10, 10.0, 400)[:, None]
    t = np.geomspace(10.0, 1e8, 300)[None, :]
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        b = spectra.planck(wl, t)
        xyz = spectra.planck_xyz(np.geomspace(10.0, 1e8, 2000))
    assert np.all(np.isfinite(b)) and np.all(b >= 0)
    assert np.all(np.isfinite(xyz)) and np.all(xyz >= 0)
    assert b.max() > 1e30  # not trivially zero: 1e8 K at 0.1 nm is enormous
    assert float(spectra.planck(360e-9, 10.0)) == 0.0  # far Wien tail: an exact zero
    assert np.all(spectra.planck_xyz(10.0) == 0.0)
    assert spectra.planck_xyz(40.0)[0] > 0.0


def test_planck_broadcasting_and_dtype():
    b = spectra.planck(np.array([400e-9, 500e-9, 600e-9])[:, None], [1000.0, 2000.0, 3000.0, 4e4])
    assert b.shape == (3, 4) and b.dtype == np.float64
    assert np.ndim(spectra.planck(500e-9, 5000)) == 0
    assert spectra.planck([500e-9], [[5000], [6000]]).shape == (2, 1)
    np.testing.assert_allclose(
        spectra.planck(500e-9, np.array([[5000.0, 6000.0]])),
        [[spectra.planck(500e-9, 5000.0), spectra.planck(500e-9, 6000.0)]],
        rtol=0,
    )


@pytest.mark.parametrize("t", [0.0, -1.0, np.nan, np.inf, -np.inf, [300.0, 0.0], [np.nan, 5.0]])
def test_planck_rejects_bad_temperature(t):
    with pytest.raises(ValueError, match="temperature"):
        spectra.planck(500e-9, t)
    with pytest.raises(ValueError, match="temperature"):
        spectra.planck_xyz(t)


@pytest.mark.parametrize("wl", [0.0, -500e-9, np.nan, np.inf, [500e-9, -1.0]])
def test_planck_rejects_bad_wavelength(wl):
    with pytest.raises(ValueError, match="wavelength"):
        spectra.planck(wl, 5000.0)


@pytest.mark.parametrize("t", [10.0, 300.0, 1000.0, 5772.0, 40000.0, 1e6, 1e8])
def test_wien_displacement(t):
    assert _peak_wavelength(t) * t == pytest.approx(WIEN_SI, rel=1e-7)


@pytest.mark.parametrize("t", [10.0, 300.0, 1000.0, 5772.0, 40000.0, 1e6, 1e8])
def test_stefan_boltzmann(t):
    # π ∫ B dλ = σ T⁴ over a grid wide enough for this T: x = hc/(λkT) from 1e-4 to 1e3.
    lam = np.geomspace(spectra.C2 / (1e3 * t), spectra.C2 / (1e-4 * t), 200_001)
    b = spectra.planck(lam, t)
    integral = _trapezoid(b * lam, np.log(lam))  # ∫ B dλ = ∫ B λ d(ln λ)
    assert np.pi * integral == pytest.approx(SIGMA_SI * t**4, rel=1e-6)


# --- public physics check 6 (docs/physics.md) -------------------------------------------------
@pytest.mark.parametrize("d", [0.0070711, 0.2294, 0.4359, 1.0, 2.2942, 4.359, 141.42])
@pytest.mark.parametrize("t", [1000.0, 5772.0, 40000.0])
def test_check6_planck_closure(t, d):
    lam = np.linspace(360e-9, 830e-9, 471)
    # Searchlight: L_obs(λ) = D^-5 L_rest(λ/D)  ==  Planck(λ, T/D).
    observed = d**-5 * spectra.planck(lam / d, t)
    direct = spectra.planck(lam, t / d)
    # atol: both forms return exact zeros below ~1e-261, at slightly different places.
    np.testing.assert_allclose(observed, direct, rtol=1e-12, atol=1e-240)
    # ... and the peak wavelength scales by D.
    assert _peak_wavelength(t / d) == pytest.approx(d * _peak_wavelength(t), rel=1e-7)
    assert _peak_wavelength(t / d) * (t / d) == pytest.approx(spectra.WIEN_B, rel=1e-7)
    # The colour, too: planck_xyz(T/D) is the CMF sum of the searchlight-transformed spectrum.
    w = np.stack(spectra.load_cmfs()[1:], 1) * 1e-9
    np.testing.assert_allclose(spectra.planck_xyz(t / d), observed @ w, rtol=1e-12, atol=1e-300)


@settings(max_examples=200, deadline=None)
@given(
    t=st.floats(10.0, 1e8),
    d=st.floats(1e-3, 1e3),
    lam=st.floats(1e-8, 1e-3),
)
def test_check6_planck_closure_property(t, d, lam):
    observed = d**-5 * float(spectra.planck(lam / d, t))
    direct = float(spectra.planck(lam, t / d))
    assert observed == pytest.approx(direct, rel=1e-11, abs=1e-240)


# --- planck_xyz -----------------------------------------------------------------------------------
def test_planck_xyz_absolute_scale_and_shapes():
    wl, x, y, z = spectra.load_cmfs()
    t = np.array([[1000.0, 2700.0, 6500.0], [10000.0, 25000.0, 40000.0]])
    got = spectra.planck_xyz(t)
    assert got.shape == (2, 3, 3)
    b = spectra.planck(wl[:, None] * 1e-9, t.ravel()[None, :])  # (471, 6)
    ref = np.stack([x @ b, y @ b, z @ b], axis=-1) * 1e-9  # Σ B x̄ Δλ, Δλ = 1e-9 m
    np.testing.assert_allclose(got.reshape(-1, 3), ref, rtol=1e-13)
    assert spectra.planck_xyz(5000.0).shape == (3,)
    assert spectra.planck_xyz([5000.0]).shape == (1, 3)
    assert spectra.planck_xyz(np.empty((0, 2)) + 1.0).shape == (0, 2, 3)
    # Many temperatures cross the internal block size: same values as one by one.
    many = np.geomspace(1000, 40000, 700)
    np.testing.assert_allclose(
        spectra.planck_xyz(many)[[0, 255, 256, 699]],
        np.stack([spectra.planck_xyz(many[i]) for i in (0, 255, 256, 699)]),
        rtol=1e-14,
    )


def test_planck_xyz_magnitude_6500k():
    # Y of 6500 K in W sr^-1 m^-2 weighted by ȳ: ∫ B ȳ dλ ≈ B(555 nm) · 106.86 nm.
    y = spectra.planck_xyz(6500.0)[1]
    assert y == pytest.approx(float(spectra.planck(555e-9, 6500.0)) * 106.86e-9, rel=0.02)
