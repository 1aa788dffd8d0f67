"""Tests for starbow.addon.core.lut: the Doppler–searchlight LUT of the Planck basis."""

from __future__ import annotations

import functools
import math

import colour
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import colorspaces, lut, spectra
from support.references import xyz_to_rgb_reference

REC709 = "Linear Rec.709"
D65 = np.array([0.3127, 0.3290])
FLOOR = 1e-4  # the ΔE normalisation floor of lut.py's "Accuracy and table size"


@functools.lru_cache(maxsize=None)
def _lut(temps: tuple, space: str = REC709, size: int = lut.DEFAULT_SIZE) -> lut.DopplerLUT:
    return lut.build_lut(temps, space, size=size)


def _delta_e(rgb_test, rgb_ref, y_rest, space=REC709, floor=FLOOR):
    """ΔE2000 after scaling both by 0.5 / max(Y_ref, floor · y_rest) (lut.py docstring)."""
    m = colorspaces.rgb_to_xyz_matrix(space)
    ref, test = rgb_ref @ m.T, rgb_test @ m.T
    s = (0.5 / np.maximum(ref[..., 1], floor * y_rest))[..., None]
    return colour.delta_E(
        colour.XYZ_to_Lab(ref * s, D65), colour.XYZ_to_Lab(test * s, D65), method="CIE 2000"
    )


def _blackbody_content(table: lut.DopplerLUT, j: int, scale: float = 1.0) -> np.ndarray:
    c = np.zeros((table.n_basis, 1, 3))
    c[j, 0] = scale * table.rest_rgb[j]
    return c


# --- d_range --------------------------------------------------------------------------------------
def test_d_range_values():
    d_min, d_max = lut.d_range(0.9)  # public check 2: γ(1-β) = 0.2294, γ(1+β) = 4.359
    assert d_min * lut.D_MARGIN == pytest.approx(0.22941573, rel=1e-7)
    assert d_max / lut.D_MARGIN == pytest.approx(4.35889894, rel=1e-7)
    assert d_min * d_max == pytest.approx(1.0, rel=1e-15)
    d_min, d_max = lut.d_range()
    gamma = 1 / math.sqrt(1 - 0.9999**2)
    assert d_max == pytest.approx(gamma * 1.9999 * 1.01, rel=1e-12)
    assert d_min == pytest.approx(gamma * 1e-4 / 1.01, rel=1e-9)
    assert d_min < gamma * (1 - 0.9999) and d_max > gamma * (1 + 0.9999)  # margin present


@pytest.mark.parametrize("beta", [0.0, 1.0, -0.5, 1.5, np.nan, np.inf])
def test_d_range_rejects_bad_beta(beta):
    with pytest.raises(ValueError, match="beta_max"):
        lut.d_range(beta)
    with pytest.raises(ValueError, match="beta_max"):
        lut.build_lut([5000.0], beta_max=beta)


# --- build_lut validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "temps", [999.0, 40001.0, [5000.0, 500.0], np.nan, [6500.0, np.nan], np.inf, [], [[5000.0]]]
)
def test_build_rejects_bad_temperatures(temps):
    with pytest.raises(ValueError, match="temperatures"):
        lut.build_lut(temps)


@pytest.mark.parametrize("size", [2, 1, 0, -5, 2.5, True])
def test_build_rejects_bad_size(size):
    with pytest.raises(ValueError, match="size"):
        lut.build_lut([5000.0], size=size)


def test_build_rejects_bad_space_and_floor():
    with pytest.raises(ValueError, match="supported"):
        lut.build_lut([5000.0], "sRGB")
    for bad in (-0.1, np.nan):
        with pytest.raises(ValueError, match="channel_floor"):
            lut.build_lut([5000.0], channel_floor=bad)


def test_build_accepts_limits_and_scalar():
    table = lut.build_lut(1000.0, size=5)
    assert table.n_basis == 1 and table.size == 5
    table = lut.build_lut([1000.0, 40000.0], "ACEScg", size=6)  # even size
    assert table.temperatures.tolist() == [1000.0, 40000.0]
    assert table.log_d[table.center_index] == 0.0
    assert table.d_min == pytest.approx(lut.d_range()[0], rel=1e-12)
    assert table.d_max > lut.d_range()[1]  # one extra step above for an even size


# --- structure ------------------------------------------------------------------------------------
def test_grid_and_shapes():
    table = _lut((1500.0, 5800.0, 20000.0))
    n, size = 3, lut.DEFAULT_SIZE
    assert table.ratio.shape == table.cross.shape == (n, size, 3)
    assert table.flagged.shape == table.rest_rgb.shape == (n, 3)
    assert table.center_index == (size - 1) // 2
    k = np.arange(size) - table.center_index
    np.testing.assert_array_equal(table.log_d, table.log_d_step * k)
    np.testing.assert_allclose(np.diff(table.log_d), table.log_d_step, rtol=1e-12)
    d_min, d_max = lut.d_range()
    assert table.d_min == pytest.approx(d_min, rel=1e-12)
    assert table.d_max == pytest.approx(d_max, rel=1e-12)  # odd size: symmetric
    rest = colorspaces.planck_rgb([1500.0, 5800.0, 20000.0])
    np.testing.assert_allclose(table.rest_rgb, rest, rtol=1e-15)
    assert np.all(np.isfinite(table.ratio)) and np.all(np.isfinite(table.cross))
    for a in (table.ratio, table.cross, table.log_d, table.flagged, table.rest_rgb):
        assert not a.flags.writeable


# --- identity at D = 1 (public physics check 1) --------------------------------------------------
@pytest.mark.parametrize("space", colorspaces.WORKING_SPACES)
def test_identity_at_d1_exact(space):
    temps = (1000.0, 1500.0, 1900.0, 2500.0, 6500.0, 40000.0)
    table = _lut(temps, space)
    k0 = table.center_index
    assert np.all(table.ratio[:, k0] == 1.0)
    assert np.all(table.cross[:, k0] == 0.0)
    for j in range(len(temps)):
        assert np.all(table.lookup(1.0, j) == 1.0)
        assert np.all(table.lookup_cross(1.0, j) == 0.0)
    # Any content at all (tinted, negative, mismatched) is unchanged at D = 1.
    c = np.random.default_rng(0).normal(size=(len(temps), 7, 5, 3))
    out = table.apply(c, np.ones((7, 5)))
    np.testing.assert_allclose(out, c.sum(0), rtol=0, atol=1e-12)
    assert np.all(table.u_of_d(1.0) == table.u_offset)


# --- exactness: blackbody/grey basis everywhere, tints where the rule does not trigger ------------
@pytest.mark.parametrize("space", colorspaces.WORKING_SPACES)
def test_blackbody_basis_maps_exactly_at_nodes(space):
    temps = (1000.0, 1500.0, 1900.0, 2500.0, 6500.0, 40000.0)
    table = _lut(temps, space, 257)
    nodes = np.exp(table.log_d)
    for j, t in enumerate(temps):
        for s in (1.0, 0.37):
            out = table.apply(_blackbody_content(table, j, s), nodes)  # (size, 3)
            ref = s * colorspaces.planck_rgb(t / nodes, space)
            # Relative to the colour's own size (channels near 0 inherit its rounding).
            scale = np.abs(ref).max(axis=-1, keepdims=True)
            assert np.all(np.abs(out - ref) <= 1e-12 * scale)
            assert np.all(out[scale[:, 0] == 0] == 0)  # redshifted to exact black


def test_unflagged_basis_is_the_plain_model_exactly():
    temps = (2500.0, 6500.0, 40000.0)
    table = _lut(temps, REC709, 257)
    assert not table.flagged.any()
    x = colorspaces.planck_rgb(np.asarray(temps)[:, None] / np.exp(table.log_d)[None, :])
    np.testing.assert_allclose(table.ratio, x / x[:, table.center_index, None, :], rtol=1e-12)
    assert np.all(table.cross == 0.0)
    # A tinted surface keeps its per-channel tint: a ⊙ X(1) → a ⊙ X(D).
    a = np.array([0.8, 0.3, 0.55])
    nodes = np.exp(table.log_d)
    for j, t in enumerate(temps):
        out = table.apply(_blackbody_content(table, j) * a, nodes)
        np.testing.assert_allclose(out, a * colorspaces.planck_rgb(t / nodes), rtol=1e-12, atol=0)


def test_tint_kept_in_unflagged_channels_of_a_flagged_basis():
    table = _lut((1500.0,), REC709, 257)
    assert table.flagged[0].tolist() == [False, False, True]
    a = np.array([0.8, 0.3, 0.55])
    nodes = np.exp(table.log_d)
    out = table.apply(_blackbody_content(table, 0) * a, nodes)
    ref = a * colorspaces.planck_rgb(1500.0 / nodes)
    np.testing.assert_allclose(out[:, :2], ref[:, :2], rtol=1e-12)
    # Blue: the blackbody part shifts exactly with the luminance-average tint ā; the residual
    # (a_b - ā) X_b(1) scales with the luminance ratio (lut.py's rule).
    w = table.luminance
    t_amount = (a * table.rest_rgb[0]) @ w / (table.rest_rgb[0] @ w)
    x = colorspaces.planck_rgb(1500.0 / nodes)
    rho = (x @ w) / (table.rest_rgb[0] @ w)
    expect_b = t_amount * x[:, 2] + (a[2] - t_amount) * table.rest_rgb[0, 2] * rho
    np.testing.assert_allclose(out[:, 2], expect_b, rtol=1e-11)


# --- the ill-conditioned-channel rule -------------------------------------------------------------
def _reference_rest_rgb_over_y(t, space):
    """RGB / Y of Planck(T) computed independently of Starbow: colour-science's blackbody
    spectrum and CIE 1931 2° table (1 nm, 360-830 nm), its own working-space matrix."""
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    shape = colour.SpectralShape(360, 830, 1)
    m = xyz_to_rgb_reference(space)  # the one independent matrix
    xyz = colour.sd_to_XYZ(colour.sd_blackbody(t, shape), cmfs.copy().align(shape),
                           method="Integration", k=1)
    rgb = m @ xyz
    return rgb / (rgb @ np.linalg.inv(m)[1])


@pytest.mark.parametrize("space", colorspaces.WORKING_SPACES)
def test_flagging_matches_measured_conditioning(space):
    """A channel is flagged where its rest value is at most ε = 5 % of the luminance,
    decided here from an independent Planck → RGB (the closest call is 0.009 from the floor:
    ACEScg at 1500 K, 0.059)."""
    t = (1000.0, 1500.0, 1900.0, 2100.0, 2200.0, 6500.0)
    # ε: the luminance-ratio rule of docs/physics.md, "Approximate" (2)
    want = [(_reference_rest_rgb_over_y(x, space) <= 0.05).tolist() for x in t]
    assert _lut(t, space, 17).flagged.tolist() == want
    assert any(any(row) for row in want) and not all(all(row) for row in want)
    rest = colorspaces.planck_rgb(1900.0)
    assert -1e-4 < rest[2] / (rest @ colorspaces.luminance_weights(REC709)) < 0


def test_rule_bounds_the_multipliers():
    # The naive per-channel ratio at 1900 K (Rec.709 blue ≈ -8e-5 Y) reaches ~1e5 times the
    # luminance ratio and flips sign; R and Q stay within ~41 times it everywhere.
    temps = tuple(np.geomspace(1000, 40000, 40)) + (1900.0,)
    table = _lut(temps, REC709, 513)
    x = colorspaces.planck_rgb(np.asarray(temps)[:, None] / np.exp(table.log_d)[None, :])
    w = table.luminance
    rho = (x @ w) / (table.rest_rgb @ w)[:, None]  # (n, size)
    ok = rho > 0  # not redshifted to exact black
    naive = x / table.rest_rgb[:, None, :]
    assert np.max(np.abs(naive[ok]) / rho[ok][:, None]) > 1e4
    assert np.max(np.abs(table.ratio[ok]) / rho[ok][:, None]) < 42
    y1 = (table.rest_rgb @ w)[:, None]
    y_obs = x @ w
    assert np.max(np.abs(table.cross[ok]) * (y1 / np.where(ok, y_obs, 1.0))[ok][:, None]) < 5
    assert np.all(table.ratio[~ok] == 0) and np.all(table.cross[~ok] == 0)
    # A 3e-3·Y mismatch of the content (Blender's blackbody fit error) changes the output by
    # at most 25 · 3e-3 of the observed luminance (measured: 22), in any channel, flagged or not.
    for j in list(range(0, 40, 3)) + [40]:
        nodes = np.exp(table.log_d)
        c = _blackbody_content(table, j)
        dc = np.zeros_like(c)
        dc[j, 0] = 3e-3 * (table.rest_rgb[j] @ w)
        err = table.apply(c + dc, nodes) - table.apply(c, nodes)
        assert np.all(np.abs(err[ok[j]]) < 25 * 3e-3 * y_obs[j][ok[j]][:, None])  # measured 22x


# --- interpolation, clamping, NaN, n-d ------------------------------------------------------------
def test_lookup_is_linear_in_log_d():
    table = _lut((1000.0, 6500.0), REC709, 65)
    for f in (0.25, 0.5, 0.9):
        d = np.exp(table.log_d[:-1] + f * table.log_d_step)
        for j in range(2):
            expect = (1 - f) * table.ratio[j, :-1] + f * table.ratio[j, 1:]
            np.testing.assert_allclose(table.lookup(d, j), expect, rtol=1e-9)
            expect = (1 - f) * table.cross[j, :-1] + f * table.cross[j, 1:]
            np.testing.assert_allclose(table.lookup_cross(d, j), expect, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(table.lookup(np.exp(table.log_d), 1), table.ratio[1], rtol=1e-12)


def test_clamping_outside_range_and_nan():
    table = _lut((1000.0, 6500.0), REC709, 65)
    lo, hi = table.ratio[1, 0], table.ratio[1, -1]
    got = table.lookup([table.d_min * 0.5, 0.0, -3.0, -np.inf, table.d_max * 2, np.inf], 1)
    np.testing.assert_array_equal(got[:4], np.broadcast_to(lo, (4, 3)))
    np.testing.assert_array_equal(got[4:], np.broadcast_to(hi, (2, 3)))
    got = table.lookup([np.nan, 1.0], 0)
    assert np.all(np.isnan(got[0])) and np.all(got[1] == 1.0)
    assert np.all(np.isnan(table.lookup(np.nan, 0)))
    out = table.apply(np.ones((2, 3, 3)), np.array([1.0, np.nan, 2.0]))
    assert np.all(np.isnan(out[1])) and np.all(np.isfinite(out[[0, 2]]))
    assert np.all(np.isfinite(table.apply(np.ones((2, 3, 3)), [np.nan] * 3, "geometry")))
    u = table.u_of_d([np.nan, 0.0, np.inf])
    assert np.isnan(u[0]) and u[1] == pytest.approx(0.5 / 65) and u[2] == pytest.approx(64.5 / 65)


def test_lookup_index_errors():
    table = _lut((1000.0, 6500.0), REC709, 65)
    for j in (-1, 2):
        with pytest.raises(IndexError):
            table.lookup(1.0, j)
        with pytest.raises(IndexError):
            table.lookup_cross(1.0, j)


def test_n_dimensional_d():
    table = _lut((1500.0, 6500.0), REC709, 129)
    rng = np.random.default_rng(3)
    d = np.exp(rng.uniform(-5, 5, size=(2, 3, 4)))
    r = table.lookup(d, 0)
    assert r.shape == (2, 3, 4, 3)
    np.testing.assert_array_equal(r[1, 2, 3], table.lookup(d[1, 2, 3], 0))
    assert table.lookup(2.0, 0).shape == (3,)
    c = rng.random((2, 2, 3, 4, 3))
    out = table.apply(c, d)
    assert out.shape == (2, 3, 4, 3)
    np.testing.assert_allclose(out[1, 0, 2], table.apply(c[:, 1, 0, 2], d[1, 0, 2]), rtol=1e-14)
    # D broadcasts against the image (one D per row here).
    assert table.apply(c, d[:, :1, :1]).shape == (2, 3, 4, 3)
    assert table.u_of_d(d).shape == d.shape


# --- effects --------------------------------------------------------------------------------------
def test_effects():
    table = _lut((1500.0, 6500.0), REC709, 129)
    rng = np.random.default_rng(5)
    c = rng.random((2, 10, 3))
    d = np.exp(rng.uniform(-4, 4, 10))
    np.testing.assert_array_equal(table.apply(c, d, "geometry"), c.sum(0))
    np.testing.assert_allclose(
        table.apply(c, d, "doppler"), table.apply(c, d, "all") * d[:, None] ** 5, rtol=1e-14
    )
    for bad in ("none", "ALL", "searchlight", None):
        with pytest.raises(ValueError, match="effects"):
            table.apply(c, d, bad)
    for bad_shape in ((3, 10, 3), (2, 10, 4), (3,)):
        with pytest.raises(ValueError, match="channels"):
            table.apply(np.ones(bad_shape), d)


def test_effects_against_direct_spectral_integration():
    # Independent of Planck closure: integrate the shifted rest spectrum itself.
    t, table = 2700.0, _lut((2700.0,), REC709, 257)
    wl_nm, x, y, z = spectra.load_cmfs()
    lam = wl_nm * 1e-9
    w = np.stack([x, y, z], 1) * 1e-9
    m = colorspaces.xyz_to_rgb_matrix(REC709)
    for d in np.exp(table.log_d[[10, 100, 128, 150, 240]]):
        shifted = spectra.planck(lam / d, t)  # L_rest(λ/D): the wavelength shift only
        doppler = (shifted @ w) @ m.T
        searchlight = d**-5 * doppler  # D^-5 L_rest(λ/D)
        c = _blackbody_content(table, 0)
        np.testing.assert_allclose(table.apply(c, d, "doppler")[0], doppler, rtol=1e-11)
        np.testing.assert_allclose(table.apply(c, d, "all")[0], searchlight, rtol=1e-11)


# --- texture export -------------------------------------------------------------------------------
def test_image_rows_and_texture_coordinates():
    table = _lut((1000.0, 2500.0, 20000.0), REC709, 65)
    rows = table.to_image_rows()
    assert rows.shape == (6, 65, 4) and rows.dtype == np.float32
    assert table.n_image_rows == 6
    np.testing.assert_array_equal(rows[..., 3], 1.0)
    np.testing.assert_array_equal(rows[:3, :, :3], table.ratio.astype(np.float32))
    np.testing.assert_array_equal(rows[3:, :, :3], table.cross.astype(np.float32))
    assert np.all(rows[4:, :, :3] == 0.0)  # 2500 K, 20000 K: no flagged channel
    assert np.all(np.isfinite(rows))
    assert table.v_of_row(0) == pytest.approx(0.5 / 6)
    assert table.v_of_row(5) == pytest.approx(5.5 / 6)
    # Texel centres: u = (i + 0.5) / size at the nodes.
    centres = (np.arange(65) + 0.5) / 65
    np.testing.assert_allclose(table.u_of_d(np.exp(table.log_d)), centres, atol=1e-13)
    assert table.u_of_d(1.0) == table.u_offset == (table.center_index + 0.5) / 65
    # A bilinear texture lookup (extension EXTEND, pixel centres) at u reproduces lookup().
    d = np.exp(np.random.default_rng(2).uniform(-5.5, 5.5, 500))
    u = table.u_of_d(d)
    p = np.clip(u * table.size - 0.5, 0, table.size - 1)
    i0 = np.minimum(np.floor(p).astype(int), table.size - 2)
    f = (p - i0)[:, None]
    for j in range(3):
        r, q = table.lookup(d, j), table.lookup_cross(d, j)
        # float32 texels: relative 2e-6 of the pixel's multipliers, and float32's smallest normal.
        scale = np.maximum(np.abs(r).max(-1), np.abs(q).max(-1))[:, None]
        tex = rows[j, i0, :3] * (1 - f) + rows[j, i0 + 1, :3] * f
        assert np.all(np.abs(tex - r) <= 2e-6 * scale + 1e-37)
        tex = rows[3 + j, i0, :3] * (1 - f) + rows[3 + j, i0 + 1, :3] * f
        assert np.all(np.abs(tex - q) <= 2e-6 * scale + 1e-37)
    assert table.u_scale == pytest.approx(1 / (table.log_d_step * 65))


# --- accuracy: ΔE2000 < 0.1 at DEFAULT_SIZE -------------------------------------------------------
def _worst_in_cells(table, j, fractions=(0.25, 0.5, 0.75)):
    ln_d = (table.log_d[:-1, None] + np.asarray(fractions) * table.log_d_step).ravel()
    d = np.exp(ln_d)
    got = table.apply(_blackbody_content(table, j), d)
    ref = colorspaces.planck_rgb(table.temperatures[j] / d, table.working_space)
    de = _delta_e(got, ref, table.rest_rgb[j] @ table.luminance, table.working_space)
    k = int(np.argmax(de))
    return float(de[k]), float(d[k])


def test_default_size_meets_delta_e_on_all_cells_and_is_near_minimal():
    temps = (1000.0, 1200.0, 2000.0, 6500.0, 40000.0)
    table = _lut(temps)
    worst = [_worst_in_cells(table, j) for j in range(len(temps))]
    assert max(w for w, _ in worst) < 0.1
    # The binding case is the reddest basis in its steep Wien tail near D ≈ 1.44.
    de_1000, d_1000 = worst[0]
    assert 0.05 < de_1000 < 0.1 and 1.3 < d_1000 < 1.6
    # Half the size fails: the requirement really constrains DEFAULT_SIZE.
    half = _lut((1000.0,), REC709, (lut.DEFAULT_SIZE - 1) // 2 + 1)
    assert _worst_in_cells(half, 0)[0] > 0.1


@settings(max_examples=40, deadline=None)
@given(
    t=st.floats(lut.T_MIN, lut.T_MAX),
    ln_d=st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=64),
    space=st.sampled_from(colorspaces.WORKING_SPACES),
)
def test_delta_e_below_threshold_random(t, ln_d, space):
    table = lut.build_lut([t], space)
    d = np.exp(np.clip(ln_d, table.log_d[0], table.log_d[-1]))
    got = table.apply(_blackbody_content(table, 0), d)
    ref = colorspaces.planck_rgb(t / d, space)
    de = _delta_e(got, ref, table.rest_rgb[0] @ table.luminance, space)
    assert np.all(de < 0.1), (t, d[np.argmax(de)], de.max())


def test_delta_e_dense_random_sample():
    rng = np.random.default_rng(20240601)
    temps = tuple(np.exp(rng.uniform(np.log(1000), np.log(40000), 24)).tolist()) + (1000.0,)
    table = _lut(temps)
    d = np.exp(rng.uniform(table.log_d[0], table.log_d[-1], 4000))
    worst = 0.0
    for j in range(len(temps)):
        got = table.apply(_blackbody_content(table, j), d)
        ref = colorspaces.planck_rgb(temps[j] / d)
        worst = max(worst, float(_delta_e(got, ref, table.rest_rgb[j] @ table.luminance).max()))
    assert 0.0 < worst < 0.1
