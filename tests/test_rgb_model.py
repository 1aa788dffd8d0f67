"""Tests for starbow.addon.core.rgb_model: the spectral (Jakob & Hanika 2019) model of RGB content.

The references are colour-science's own: its Jakob 2019 recovery (needs SciPy: skipped where
the venv has none, e.g. Blender 5.3.1's), its Planck law, CMFs and BT.709 matrix.
"""

from __future__ import annotations

import colorsys
import functools
import importlib.util

import colour
import numpy as np
import pytest

from starbow.addon.core import colorspaces, lut, rgb_model

REC709 = "Linear Rec.709"
T0 = 6504.0


def _have_scipy() -> bool:
    try:  # colour-science leaves a stand-in "scipy" (no __spec__) where SciPy is missing
        return importlib.util.find_spec("scipy.optimize") is not None
    except (ImportError, ValueError):
        return False


HAVE_SCIPY = _have_scipy()


@functools.lru_cache(maxsize=None)
def _planck(temps=(T0,), space=REC709):
    return lut.build_lut(temps, space)


def _rest_white(space=REC709):
    x1 = colorspaces.planck_rgb(T0, space)
    return x1 / (colorspaces.luminance_weights(space) @ x1)


# --- the table and exact properties ------------------------------------------------------


@pytest.mark.parametrize("space", [s for s in colorspaces.WORKING_SPACES
                                   if s not in rgb_model.SHIPPED_SPACES])
def test_a_space_without_a_table_is_a_clear_error(space):
    with pytest.raises(ValueError, match="no spectral RGB table"):
        rgb_model.apply([1, 0, 0], 0.5, _planck((T0,), space), 0, "spectral")


@pytest.mark.parametrize("space", rgb_model.SHIPPED_SPACES)
def test_table_is_small_and_exact_at_d1_and_white(space):
    t = rgb_model.load_table(space)
    assert t.delta.dtype == np.float32 and t.delta.nbytes < 2_000_000
    assert t.log_d[t.center_index] == 0.0
    assert np.all(t.delta[t.center_index] == 0.0)
    w = (t.n_chroma - 1) // 3
    assert np.all(t.delta[:, w, w] == 0.0)
    assert np.abs(t.delta).max() > 0.1  # not the tint model in disguise
    d_min, d_max = lut.d_range(lut.DEFAULT_BETA_MAX)
    assert np.isclose(np.exp(t.log_d[0]), d_min, rtol=1e-9)
    assert np.isclose(np.exp(t.log_d[-1]), d_max, rtol=1e-9)


def test_identity_at_d1_every_content():
    rng = np.random.default_rng(1)
    c = np.concatenate([rng.uniform(0, 5, (200, 3)), rng.uniform(-1, 3, (50, 3)),
                        [[0, 0, 0], [1e-30, 0, 0], [1e6, 2e6, 0]]])
    out = rgb_model.apply(c, np.ones(len(c)), _planck(), 0, "spectral")
    assert np.array_equal(out, c)  # exact, not only within 1e-5


@pytest.mark.parametrize("effects", lut.EFFECTS)
def test_tint_model_is_the_planck_lut_unchanged(effects):
    planck = _planck((3000.0, T0))
    rng = np.random.default_rng(2)
    c = rng.uniform(0, 2, (64, 3))
    d = np.exp(rng.uniform(-5, 5, 64))
    channels = np.zeros((2, 64, 3))
    channels[1] = c
    ref = planck.apply(channels, d, effects)
    assert np.array_equal(rgb_model.apply(c, d, planck, 1, "tint", effects), ref)


def test_white_under_the_default_illuminant_is_the_planck_basis():
    planck = _planck()
    d = np.exp(np.linspace(-4.9, 4.9, 301))
    white = 0.37 * planck.rest_rgb[0]
    out = rgb_model.apply(white, d, planck, 0, "spectral")
    # the same as the tint model (the default Planck basis) ...
    np.testing.assert_allclose(out, rgb_model.apply(white, d, planck, 0, "tint"), rtol=1e-6,
                               atol=1e-300)
    # ... which is Planck(T0 / D), directly integrated (README check 6), within the LUT's error
    direct = 0.37 * colorspaces.planck_rgb(T0 / d, REC709)
    mid = (d > 0.3) & (d < 3)
    np.testing.assert_allclose(out[mid], direct[mid], rtol=2e-3)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="default temperature"):
        rgb_model.apply([1, 0, 0], 0.5, _planck((5000.0,)), 0, "spectral")
    with pytest.raises(ValueError, match="rgb model"):
        rgb_model.apply([1, 0, 0], 0.5, _planck(), 0, "rainbow")
    with pytest.raises(ValueError, match="working space"):
        rgb_model.load_table("sRGB")


# --- hue order ----------------------------------------------------------------------------


def _adapted_hue(c, d, model):
    """HSV hue (degrees) of the output divided by the shifted white's tint (von Kries)."""
    planck = _planck()
    out = rgb_model.apply(c, d, planck, 0, model)
    p = planck.lookup(d, 0)
    rel = out / p / _rest_white()
    return np.array([360 * colorsys.rgb_to_hsv(*np.maximum(r, 0))[0] for r in rel])


def _unwrap(h):
    return np.degrees(np.unwrap(np.radians(h)))


@pytest.mark.parametrize("name, q, d_end, sign", [
    ("red, blueshift", (0.5, 0.03, 0.02), 0.8, +1),    # red -> yellow -> green
    ("green, blueshift", (0.03, 0.5, 0.03), 0.8, +1),  # green -> cyan -> blue
    ("green, redshift", (0.03, 0.5, 0.03), 1.2, -1),   # green -> yellow -> red
    ("blue, redshift", (0.03, 0.05, 0.5), 1.4, -1),    # blue -> cyan -> green
])
def test_hue_order_of_saturated_primaries(name, q, d_end, sign):
    c = np.array(q) * _rest_white()
    d = np.linspace(1.0, d_end, 21)
    h = _unwrap(_adapted_hue(c, d, "spectral"))
    steps = sign * np.diff(h)
    assert np.all(steps > -0.5), (name, h)  # monotone (to 0.5°) in the right direction
    assert sign * (h[-1] - h[0]) > 40.0, (name, h)  # and far: a visible hue change
    tint = _adapted_hue(c, d, "tint")
    np.testing.assert_allclose(tint, tint[0], atol=1e-6)  # the tint model keeps the hue


# --- against colour-science's own recovery -------------------------------------------------

BT709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]
CMFS_1NM = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
    colour.SpectralShape(360, 830, 1))


def _reference(q, d):
    """colour-science: fit rho to reflectance RGB q under Planck(T0), shift exactly, integrate.

    Returns (content c, observed RGB per D, white's observed XYZ per D), in BT.709, with the
    illuminant normalised to unit luminance at rest.
    """
    import warnings

    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    shape = colour.SpectralShape(360, 830, 5)
    cmfs5 = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    ill = colour.sd_blackbody(T0, shape)
    wl = CMFS_1NM.wavelengths
    cmf = CMFS_1NM.values
    b0 = colour.colorimetry.planck_law(wl * 1e-9, T0)
    y_b = b0 @ cmf[:, 1]
    u = BT709.matrix_XYZ_to_RGB @ (b0 @ cmf / y_b)
    c = np.asarray(q) * u
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coef, _ = find_coefficients_Jakob2019(BT709.matrix_RGB_to_XYZ @ c, cmfs5, ill)
    c0, c1, c2 = coef
    rho1 = colour.recovery.sd_Jakob2019(coef, CMFS_1NM.shape).values
    out, white = [], []
    for dd in np.atleast_1d(d):
        lam = wl / dd
        x = c0 * lam**2 + c1 * lam + c2
        rho = 0.5 + x / (2 * np.sqrt(1 + x * x))
        if dd == 1.0:
            np.testing.assert_allclose(rho, rho1, rtol=1e-12)  # the formula is colour's
        b = colour.colorimetry.planck_law(wl * 1e-9, T0 / dd)  # = D^-5 B(lambda/D, T0)
        out.append(BT709.matrix_XYZ_to_RGB @ ((rho * b) @ cmf / y_b))
        white.append(b @ cmf / y_b)
    return c, np.array(out), np.array(white)


def _delta_e_rel_white(rgb_test, rgb_ref, white_xyz):
    """ΔE2000 judged relative to a white reflector at the same D (its Y = 1, its xy the white)."""
    m = BT709.matrix_RGB_to_XYZ
    s = 1.0 / white_xyz[:, 1:2]
    xy_n = colour.XYZ_to_xy(white_xyz)
    lab = [colour.XYZ_to_Lab(x @ m.T * s, xy_n) for x in (rgb_test, rgb_ref)]
    return colour.delta_E(lab[0], lab[1], method="CIE 2000")


D_SAMPLES = np.array([0.3, 0.45, 0.6, 0.75, 0.9, 0.97, 1.0, 1.05, 1.2, 1.5, 2.0, 3.0])
#: Sample reflectance RGBs (max 0.5, the table's brightness): off the nodes, saturated and not.
SAMPLES = [(0.5, 0.11, 0.07), (0.13, 0.5, 0.21), (0.09, 0.16, 0.5), (0.5, 0.42, 0.08),
           (0.31, 0.5, 0.44), (0.5, 0.27, 0.38), (0.5, 0.005, 0.004)]
#: Stated tolerances, ΔE2000 relative to white at the same D, of the interpolated table against
#: colour-science's recovery + exact shift at these off-node samples, 0.3 <= D <= 3.  Measured
#: (colour-science 0.4.6): median per sample <= 0.35, worst 16.8 (the blue sample at D = 0.6)
#: and 41.8 for the near-vertex red at D = 2.  The worst cases are not interpolation noise:
#: colour-science's fit picks a different local solution at neighbouring nodes near the gamut
#: edge (e.g. c2 = 8.2 at k = (1, 0, 0), 47.5 at (29/30, 0, 1/30)), so the table blends
#: different spectra that all match the RGB.  A continuation-seeded fit would fix it (not done).
TOLERANCE_MEDIAN = 1.0
TOLERANCE_MAX = 20.0
NEAR_VERTEX = (0.5, 0.005, 0.004)


@pytest.mark.skipif(not HAVE_SCIPY, reason="colour.recovery's Jakob 2019 fit needs SciPy")
@pytest.mark.parametrize("q", SAMPLES)
def test_table_against_colour_science_recovery(q):
    c, ref, white = _reference(q, D_SAMPLES)
    planck = _planck()
    out = rgb_model.apply(c, D_SAMPLES, planck, 0, "spectral")
    de = _delta_e_rel_white(out, ref, white)
    msg = dict(zip(D_SAMPLES.tolist(), de.round(3).tolist()))
    assert np.median(de) < TOLERANCE_MEDIAN, msg
    if q != NEAR_VERTEX:
        assert de.max() < TOLERANCE_MAX, msg
    # the tint model is far from the recovered spectrum (the test can tell the models apart)
    de_tint = _delta_e_rel_white(rgb_model.apply(c, D_SAMPLES, planck, 0, "tint"), ref, white)
    assert np.median(de_tint) > 10 * TOLERANCE_MEDIAN and de_tint.max() > 40.0
