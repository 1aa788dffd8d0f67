"""The varying-temperature Planck table (addon/core/vartemp.py) against Planck's law integrated
with colour-science's CIE 1931 2° observer (independent of Starbow's spectra module)."""

import math

import numpy as np
import pytest

from starbow.addon.core import lut, vartemp

colour = pytest.importorskip("colour")

from support.references import BT709, planck_xyz, rgb_to_xyz, uv  # noqa: E402  (colour-science)


def to_rgb(xyz):
    return colour.XYZ_to_RGB(xyz, BT709)


@pytest.fixture(scope="module")
def table():
    return vartemp.build_planck_table()


def _weighted(c, t, table):
    return (c @ table.luminance) * np.log(t)


def test_a_varying_blackbody_is_observed_as_planck_at_t_over_d(table):
    rng = np.random.default_rng(1)
    t = np.exp(rng.uniform(math.log(1000), math.log(40000), 500))
    beta = rng.uniform(-0.99, 0.99, 500)
    d = 1 / np.sqrt(1 - beta ** 2) * (1 - beta * rng.uniform(-1, 1, 500))
    c = to_rgb(planck_xyz(t)) * rng.uniform(0.1, 10, 500)[:, None]  # any strength
    out = rgb_to_xyz(table.apply(c, _weighted(c, t, table), d))
    ref = planck_xyz(t / d) * (rgb_to_xyz(c)[:, 1] / planck_xyz(t)[:, 1])[:, None]
    keep = ref[:, 1] > 1e-4 * rgb_to_xyz(c)[:, 1]
    assert keep.sum() > 300
    assert np.abs(uv(out[keep]) - uv(ref[keep])).max() < 1e-4
    assert np.abs(out[keep, 1] / ref[keep, 1] - 1).max() < 1e-3


def test_a_tinted_emitter_keeps_its_tint_and_each_pixel_its_own_temperature(table):
    t = np.array([2500.0, 6000.0, 10000.0])
    d = np.array([0.7, 1.3, 2.0])
    tint = np.array([0.8, 1.0, 0.9])
    c = to_rgb(planck_xyz(t)) * tint
    out = table.apply(c, _weighted(c, t, table), d)
    ref = to_rgb(planck_xyz(t / d)) * tint
    np.testing.assert_allclose(out, ref, rtol=2e-3)


def test_identity_at_rest_and_the_effects(table):
    c = np.array([[1.0, 0.2, 0.05], [0.3, 0.3, 0.3]])
    a = (c @ table.luminance) * np.log([1500.0, 8000.0])
    np.testing.assert_allclose(table.apply(c, a, 1.0), c, rtol=1e-12)
    np.testing.assert_array_equal(table.apply(c, a, 2.0, "geometry"), c)
    np.testing.assert_allclose(table.apply(c, a, 2.0, "doppler"),
                               table.apply(c, a, 2.0) * 32.0, rtol=1e-12)
    with pytest.raises(ValueError):
        table.apply(c, a, 1.0, "colour")


def test_black_pixels_stay_black_and_finite(table):
    out = table.apply(np.zeros((4, 3)), np.zeros(4), np.array([0.01, 1.0, 5.0, 100.0]))
    assert np.all(out == 0.0)


def test_the_basis_lut_and_the_table_agree(table):
    """At a constant temperature the per-pixel table is the basis LUT of that temperature."""
    basis = lut.build_lut([1500.0, 5900.0])
    d = np.geomspace(0.3, 3, 50)  # where the basis LUT itself is better than 1e-3
    for j, t in enumerate(basis.temperatures):
        c = np.broadcast_to(np.array([0.7, 0.5, 0.2]), (50, 3))
        a = (c @ table.luminance) * math.log(t)
        ref = basis.apply(np.stack([c if k == j else 0 * c for k in range(2)]), d)
        np.testing.assert_allclose(table.apply(c, a, d), ref, rtol=3e-3, atol=1e-5)


def test_image_rows(table):
    rows = table.to_image_rows()
    assert rows.shape == (3, table.size, 4) and rows.dtype == np.float32
    np.testing.assert_allclose(rows[2, :, 0], table.log_y, rtol=1e-6)


def test_nearest_basis_error_grows_with_the_spread():
    d = [0.5, 2.0]
    narrow = vartemp.nearest_basis_error(np.geomspace(5000, 5500, 16), np.ones(16), 5244, d)
    wide = vartemp.nearest_basis_error(np.geomspace(2500, 10000, 16), np.ones(16), 5000, d)
    assert np.all(narrow[0] < wide[0]) and np.all(wide[0] > 0.01)
