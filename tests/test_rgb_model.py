"""Tests for starbow.addon.core.rgb_model: the spectral (Jakob & Hanika 2019) model of RGB content.

The references are colour-science's own: its Jakob 2019 recovery (needs SciPy), its Planck law,
CMFs and RGB colourspace matrices (derived here as ``tests/test_colorspaces.py`` does, not taken
from Starbow).  Tests that need colour-science, or its recovery's SciPy, skip where the venv
lacks them; the exact properties (identity at D = 1, white, hue order) need neither.
"""

from __future__ import annotations

import colorsys
import functools
import importlib.util
import math
import warnings

import numpy as np
import pytest

from starbow.addon.core import colorspaces, lut, rgb_model

try:
    import colour
except ImportError:  # pragma: no cover - the dev venvs have it
    colour = None

REC709 = "Linear Rec.709"
T0 = 6504.0
SPACES = rgb_model.SHIPPED_SPACES


def _have_scipy() -> bool:
    try:  # colour-science leaves a stand-in "scipy" (no __spec__) where SciPy is missing
        return importlib.util.find_spec("scipy.optimize") is not None
    except (ImportError, ValueError):
        return False


HAVE_SCIPY = _have_scipy()
needs_recovery = pytest.mark.skipif(
    colour is None or not HAVE_SCIPY,
    reason=("needs colour-science" if colour is None
            else "colour.recovery's Jakob 2019 fit needs SciPy"))


@functools.lru_cache(maxsize=None)
def _planck(temps=(T0,), space=REC709):
    return lut.build_lut(temps, space)


def _rest_white(space=REC709):
    x1 = colorspaces.planck_rgb(T0, space)
    return x1 / (colorspaces.luminance_weights(space) @ x1)


# --- the tables and exact properties -----------------------------------------------------


def test_every_working_space_has_a_table():
    assert set(SPACES) == set(colorspaces.WORKING_SPACES)
    for space in SPACES:
        assert rgb_model.load_table(space).working_space == space


def test_a_space_without_a_table_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(rgb_model, "table_file_stem", lambda space: "rgb_jakob2019_none")
    rgb_model.load_table.cache_clear()
    try:
        with pytest.raises(ValueError, match="no spectral RGB table"):
            rgb_model.apply([1, 0, 0], 0.5, _planck(), 0, "spectral")
    finally:
        rgb_model.load_table.cache_clear()


@pytest.mark.parametrize("space", SPACES)
def test_table_is_small_and_exact_at_d1_and_white(space):
    t = rgb_model.load_table(space)
    assert t.delta.dtype == np.float32 and t.delta.ndim == 4 and t.delta.shape[-1] == 3
    assert t.delta.shape[1] == t.delta.shape[2] and t.delta.nbytes < 1_600_000
    assert t.log_d[t.center_index] == 0.0
    assert np.all(t.delta[t.center_index] == 0.0)
    w = (t.n_chroma - 1) // 3
    assert w * 3 == t.n_chroma - 1  # white (1/3, 1/3) is a node
    assert np.all(t.delta[:, w, w] == 0.0)
    assert np.abs(t.delta).max() > 0.1  # not the tint model in disguise
    assert np.all(np.isfinite(t.delta))
    d_min, d_max = lut.d_range(lut.DEFAULT_BETA_MAX)
    assert np.isclose(np.exp(t.log_d[0]), d_min, rtol=1e-9)
    assert np.isclose(np.exp(t.log_d[-1]), d_max, rtol=1e-9)


@pytest.mark.parametrize("space", SPACES)
def test_identity_at_d1_every_content(space):
    rng = np.random.default_rng(1)
    c = np.concatenate([rng.uniform(0, 5, (200, 3)), rng.uniform(-1, 3, (50, 3)),
                        [[0, 0, 0], [1e-30, 0, 0], [1e6, 2e6, 0]]])
    out = rgb_model.apply(c, np.ones(len(c)), _planck((T0,), space), 0, "spectral")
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


@pytest.mark.parametrize("space", SPACES)
def test_white_under_the_default_illuminant_is_the_planck_basis(space):
    planck = _planck((T0,), space)
    d = np.exp(np.linspace(-4.9, 4.9, 301))
    white = 0.37 * planck.rest_rgb[0]
    out = rgb_model.apply(white, d, planck, 0, "spectral")
    # the same as the tint model (the default Planck basis) ...
    np.testing.assert_allclose(out, rgb_model.apply(white, d, planck, 0, "tint"), rtol=1e-6,
                               atol=1e-300)
    # ... which is Planck(T0 / D), directly integrated (docs/physics.md, check 6), within the LUT's
    # error
    direct = 0.37 * colorspaces.planck_rgb(T0 / d, space)
    mid = (d > 0.3) & (d < 3)
    np.testing.assert_allclose(out[mid], direct[mid], rtol=2e-3)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="default temperature"):
        rgb_model.apply([1, 0, 0], 0.5, _planck((5000.0,)), 0, "spectral")
    with pytest.raises(ValueError, match="rgb model"):
        rgb_model.apply([1, 0, 0], 0.5, _planck(), 0, "rainbow")
    with pytest.raises(ValueError, match="working space"):
        rgb_model.load_table("sRGB")
    with pytest.raises(ValueError, match="RGB table is for"):
        rgb_model.apply([1, 0, 0], 0.5, _planck(), 0, "spectral",
                        table=rgb_model.load_table(SPACES[-1]))


# --- hue order ----------------------------------------------------------------------------


def _adapted_hue(c, d, model, space):
    """HSV hue (degrees) of the output divided by the shifted white's tint (von Kries)."""
    planck = _planck((T0,), space)
    out = rgb_model.apply(c, d, planck, 0, model)
    p = planck.lookup(d, 0)
    rel = out / p / _rest_white(space)
    return np.array([360 * colorsys.rgb_to_hsv(*np.maximum(r, 0))[0] for r in rel])


def _unwrap(h):
    return np.degrees(np.unwrap(np.radians(h)))


@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("name, q, d_end, sign", [
    ("red, blueshift", (0.5, 0.03, 0.02), 0.8, +1),    # red -> yellow -> green
    ("green, blueshift", (0.03, 0.5, 0.03), 0.8, +1),  # green -> cyan -> blue
    ("green, redshift", (0.03, 0.5, 0.03), 1.2, -1),   # green -> yellow -> red
    ("blue, redshift", (0.03, 0.05, 0.5), 1.4, -1),    # blue -> cyan -> green
])
def test_hue_order_of_saturated_primaries(space, name, q, d_end, sign):
    c = np.array(q) * _rest_white(space)
    d = np.linspace(1.0, d_end, 21)
    h = _unwrap(_adapted_hue(c, d, "spectral", space))
    steps = sign * np.diff(h)
    assert np.all(steps > -0.5), (name, h)  # monotone (to 0.5°) in the right direction
    assert sign * (h[-1] - h[0]) > HUE_CHANGE_MIN, (name, h)  # and far: a visible hue change
    tint = _adapted_hue(c, d, "tint", space)
    np.testing.assert_allclose(tint, tint[0], atol=1e-6)  # the tint model keeps the hue


#: Smallest hue change (degrees) over the ranges above, in every space.  Measured (constant
#: extension beyond 360-830 nm): 46.9 (Rec.709's blue) to 204 (ACEScg's blue); every step
#: >= 0.35° in the stated direction (quadratic extension before issue #14: 42.8 to 198).
HUE_CHANGE_MIN = 40.0


# --- beyond the fit range: constant extension (issue #14) ---------------------------------


def _reflectance_ratio(c, d, space):
    """Output divided per channel by a white reflector's output at the same D."""
    planck = _planck((T0,), space)
    white = rgb_model.apply(_rest_white(space), d, planck, 0, "spectral")
    return rgb_model.apply(c, np.broadcast_to(d, c.shape[:1]), planck, 0, "spectral") / white


@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("d", [0.1, 0.3, 0.42, 2.35, 3.0])
def test_outside_the_fit_range_every_colour_is_a_grey(space, d):
    """For D < 360/830 (D > 830/360) the observed 360-830 nm read rest wavelengths beyond
    830 nm (below 360 nm) only, where rho is its constant extension rho(830) (rho(360)): every
    reflectance is seen as a grey under the shifted illuminant.  Measured: channel spread of
    out / white <= 0.0035 (Rec.709), 0.031 (the wide spaces, at vertex reflectances the fit
    misses, whose tint term the table cannot cancel); the quadratic extension of the tables
    before the fix: 0.04 to 0.8."""
    rng = np.random.default_rng(5)
    q = rng.dirichlet((1.0, 1.0, 1.0), 300)
    q = 0.5 * q / q.max(axis=1, keepdims=True)
    ratio = _reflectance_ratio(q * _rest_white(space), d, space)
    spread = ratio.max(axis=1) - ratio.min(axis=1)
    assert spread.max() < (0.01 if space == REC709 else 0.05), (space, d, spread.max())


@pytest.mark.skipif(colour is None, reason="needs colour-science")
def test_receding_red_darkens_and_does_not_turn_blue():
    """The gallery's red panel (Linear Rec.709), receding at beta = 0.3 (D = 1.36): the observed
    blue reads the rest 265-360 nm, below the fit range.  The fitted quadratic rises again
    there and rendered the panel a vivid blue (CIELAB relative to the shifted white: L* 32,
    C* 75, h 294°); with rho held at rho(360) = 0.06 it is a dark, much less saturated
    blue-grey (L* 31 from 52 at rest, C* 28, h 264°; colour-science's recovery of it,
    constant-extended, at the fit brightness: C* 16; measured red reflectances of
    colour-science's datasets, exactly shifted: L* 27, C* <= 9).

    Not in the wide spaces: the same colour is fitted there at another brightness (max
    reflectance RGB 0.5 in that space), to a reflectance high already at 360-400 nm, inside
    the fit range, where the CMFs hardly constrain it; it stays blue (recovery: C* 68).
    """
    space = REC709
    c = np.array([0.80, 0.04, 0.03])
    d = np.array([1.0, math.sqrt(1.3 / 0.7)])
    planck = _planck((T0,), space)
    out = rgb_model.apply(c, d, planck, 0, "spectral")
    white = rgb_model.apply(_rest_white(space), d, planck, 0, "spectral")
    m = _colour_rgb_to_xyz(space)
    lch = [colour.Lab_to_LCHab(colour.XYZ_to_Lab(o @ m.T / (w @ m.T)[1],
                                                 colour.XYZ_to_xy(w @ m.T)))
           for o, w in zip(out, white)]
    assert lch[0][1] > 50 and (lch[0][2] < 60 or lch[0][2] > 340), lch  # a red at rest
    assert lch[1][1] < 35, lch  # no vivid colour: not blue
    assert lch[1][0] < lch[0][0] - 10, lch  # and darker


# --- against colour-science's own recovery -------------------------------------------------

D65 = np.array([0.3127, 0.3290])  # Blender/OCIO's D65


@functools.lru_cache(maxsize=None)
def _colour_rgb_to_xyz(space):
    """RGB → XYZ(D65) from colour-science's primaries, adapted as OCIO does (test_colorspaces)."""
    if space == "Linear Rec.709":
        prim, white, cat = colour.RGB_COLOURSPACES["ITU-R BT.709"].primaries, D65, None
    elif space == "Linear Rec.2020":
        prim, white, cat = colour.RGB_COLOURSPACES["ITU-R BT.2020"].primaries, D65, None
    elif space == "ACEScg":
        cs = colour.RGB_COLOURSPACES["ACEScg"]
        prim, white, cat = cs.primaries, cs.whitepoint, "Bradford"
    npm = colour.normalised_primary_matrix(prim, white)
    if cat:
        npm = colour.adaptation.matrix_chromatic_adaptation_VonKries(
            colour.xy_to_XYZ(white), colour.xy_to_XYZ(D65), cat) @ npm
    return npm


def _reference(q, d, space):
    """colour-science: fit rho to reflectance RGB q under Planck(T0), shift exactly, integrate.

    Beyond its 360-830 nm fit range rho is extended as a constant (colour-science's default
    ``'Constant'`` extrapolator of its recovered spectral distribution), as the tables are.
    Returns (content c, observed RGB per D, white's observed XYZ per D), in ``space``, with the
    illuminant normalised to unit luminance at rest.
    """
    from colour.recovery.jakob2019 import find_coefficients_Jakob2019

    m_rgb2xyz = _colour_rgb_to_xyz(space)
    m_xyz2rgb = np.linalg.inv(m_rgb2xyz)
    shape = colour.SpectralShape(360, 830, 5)
    cmfs5 = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(shape)
    ill = colour.sd_blackbody(T0, shape)
    cmfs1 = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(
        colour.SpectralShape(360, 830, 1))
    wl, cmf = cmfs1.wavelengths, cmfs1.values
    b0 = colour.colorimetry.planck_law(wl * 1e-9, T0)
    y_b = b0 @ cmf[:, 1]
    u = m_xyz2rgb @ (b0 @ cmf / y_b)
    c = np.asarray(q) * u
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coef, _ = find_coefficients_Jakob2019(m_rgb2xyz @ c, cmfs5, ill)
    sd = colour.recovery.sd_Jakob2019(coef, cmfs1.shape)
    sd.extrapolator_kwargs = {"method": "Constant", "left": None, "right": None}
    out, white = [], []
    for dd in np.atleast_1d(d):
        rho = sd[wl / dd]  # colour-science's spectrum at lambda / D, constant outside its range
        b = colour.colorimetry.planck_law(wl * 1e-9, T0 / dd)  # = D^-5 B(lambda/D, T0)
        out.append(m_xyz2rgb @ ((rho * b) @ cmf / y_b))
        white.append(b @ cmf / y_b)
    return c, np.array(out), np.array(white)


def _delta_e_rel_white(rgb_test, rgb_ref, white_xyz, space):
    """ΔE2000 judged relative to a white reflector at the same D (its Y = 1, its xy the white)."""
    m = _colour_rgb_to_xyz(space)
    s = 1.0 / white_xyz[:, 1:2]
    xy_n = colour.XYZ_to_xy(white_xyz)
    lab = [colour.XYZ_to_Lab(x @ m.T * s, xy_n) for x in (rgb_test, rgb_ref)]
    return colour.delta_E(lab[0], lab[1], method="CIE 2000")


D_SAMPLES = np.array([0.3, 0.45, 0.6, 0.75, 0.9, 0.97, 1.0, 1.05, 1.2, 1.5, 2.0, 3.0])
BAND = (D_SAMPLES >= 0.7) & (D_SAMPLES <= 1.4)
#: Sample reflectance RGBs (max 0.5, the tables' brightness): off the nodes, saturated and not;
#: the last is within 0.01 of the red vertex.
SAMPLES = [(0.5, 0.11, 0.07), (0.13, 0.5, 0.21), (0.09, 0.16, 0.5), (0.5, 0.42, 0.08),
           (0.31, 0.5, 0.44), (0.5, 0.27, 0.38), (0.5, 0.005, 0.004)]
NEAR_VERTEX = (0.5, 0.005, 0.004)
#: Stated tolerances: ΔE2000 (relative to white at the same D) of the interpolated table against
#: colour-science's recovery at the sample colour + exact shift (rho constant beyond 360-830
#: nm, as the tables), 0.3 <= D <= 3, per sample: the median, the worst over 0.7 <= D <= 1.4
#: and the worst over the whole range.  Measured (colour-science 0.4.7, 43 x 43 x 65 tables),
#: off-vertex samples: median <= 0.52, band <= 1.6, worst 2.2 (ACEScg's red sample at D = 1.5);
#: the near-vertex red: median 1.1 / 1.8 / 1.0, band 13.6 / 7.9 / 9.6, worst 17.6 (D = 1.5) /
#: 7.9 / 9.6 (Rec.709 / Rec.2020 / ACEScg).  (With the quadratic extrapolation of the tables
#: before issue #14, against the same quadratic reference: worst 4.2 and 43.9.)
#: The table's worst cases are interpolation error, not fit error (continuation and cold-start
#: fits agree at these colours): near a vertex Delta changes steeply with chromaticity.  The
#: tint model, for contrast: median >= 22, worst >= 44 at every sample.
TOLERANCE_MEDIAN = 1.0
TOLERANCE_BAND = 3.0
TOLERANCE_MAX = 5.0
#: The near-vertex sample's tolerances (median, band, whole range).
TOLERANCE_VERTEX = (3.0, 20.0, 25.0)


@needs_recovery
@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("q", SAMPLES)
def test_table_against_colour_science_recovery(space, q):
    c, ref, white = _reference(q, D_SAMPLES, space)
    planck = _planck((T0,), space)
    out = rgb_model.apply(c, D_SAMPLES, planck, 0, "spectral")
    de = _delta_e_rel_white(out, ref, white, space)
    msg = dict(zip(D_SAMPLES.tolist(), de.round(3).tolist()))
    tol = TOLERANCE_VERTEX if q == NEAR_VERTEX else (TOLERANCE_MEDIAN, TOLERANCE_BAND,
                                                      TOLERANCE_MAX)
    assert np.median(de) < tol[0], msg
    assert de[BAND].max() < tol[1], msg
    assert de.max() < tol[2], msg
    # the tint model is far from the recovered spectrum (the test can tell the models apart)
    de_tint = _delta_e_rel_white(rgb_model.apply(c, D_SAMPLES, planck, 0, "tint"), ref, white,
                                 space)
    assert np.median(de_tint) > 10 * TOLERANCE_MEDIAN and de_tint.max() > 40.0, de_tint
